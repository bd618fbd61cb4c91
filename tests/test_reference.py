"""The thesis' tables as project data (``thesis_tables.json`` of the ``shared.reference``
package): the file ships in the package, and spot values match the thesis as transcribed
independently here."""
import pytest

from shared.reference import PATH, thesis_tables, thesis_value


def test_data_file_is_inside_the_package():
    assert PATH.is_file() and PATH.parent.name == "reference" and PATH.parent.parent.name == "shared"
    assert thesis_tables()["format"] == "catheter-thesis-tables"


@pytest.mark.parametrize("key,value", [
    ("table2_1_beam_vs_fem_rmse.dy_mm.B.0", 0.599),              # Table 2.1, RMSE δy, dataset B, Appr. 1
    ("table2_1_beam_vs_fem_mae.phi_rad.C.2", 0.007),             # Table 2.1, MAE φ, dataset C, FEM
    ("table3_2_catheter_prb_rmse.A.pos_mm", 0.7831),             # Table 3.2
    ("force_from_angle_ch3.rmse_gf", 1.66),                      # §3.5.3.2
    ("handle_to_angle_eq3_12.b", 3.535),                         # eq 3.12 / 4.3
    ("force_control_ch4.visual_feedback_steady_error_gf", 0.7),  # Fig. 4.16
    ("table5_2_free_space_rmse.constant_curvature.phi_deg", 12.67),
    ("table5_3_confusion_catheter1.P.2.1", 0.13),
    ("table5_4_confusion_catheter2.P.2.2", 0.81),
    ("sensor_placement_ch5.alpha", 0.57),
    ("table6_1_frequency_response.rows.7.6", 0.45),              # Table 6.1, 0.63 Hz, τ_d
    ("angle_tracking_ch6.rms_error_deg_uncompensated", 12.71),   # Fig. 6.11
    ("table6_2_fti.rows.3.2", 1050),                             # Table 6.2, Fig. 6.16
])
def test_spot_values_match_the_thesis(key, value):
    assert thesis_value(key) == pytest.approx(value)


def test_unknown_key_names_the_path():
    with pytest.raises(KeyError, match="table9_9"):
        thesis_value("table9_9.rows")

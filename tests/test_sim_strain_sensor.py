"""The simulated optical strain sensor (thesis ch. 4) and the slave's strain tip angle.

The sensor's voltages come from the rod's state; the slave's eq 4.1 maps are fitted to them
in free space, and checked against the simulator's true tip angle under load."""
from __future__ import annotations

import math

import numpy as np
import pytest

from shared.analog import AnalogSample
from sim.config import with_overrides
from sim.scenarios.setup import default_bench
from sim.strain_sensor import FibreConfig, StrainSensorConfig, StrainSensorModel, ideal_voltages, plate_state
from sim.world import World, tissue_across_tip_path
from slave.estimation.strain import StrainAngle, fit_strain, fuse_angles


def _free_sweep(cfg, handles, seed=0):
    free = with_overrides(cfg, {"tissue.point": [cfg.tissue.point[0], 0.5]})
    w = World(free, seed=seed)
    rows = []
    for d in handles:
        w.actuator.command(float(d), 0.01)
        w.advance(w.t + 2.0)
        v = np.mean([_sample(w) for _ in range(20)], axis=0)
        rows.append((d, w.truth().tip[2], *v))
    return np.asarray(rows)


def _sample(w):
    w.advance(w.t + 1e-3)
    return w.strain_sensor.read().volts


def test_voltages_follow_the_rod_and_carry_daq_effects():
    cfg = StrainSensorConfig()
    rng = np.random.default_rng(1)
    model = StrainSensorModel(cfg, rng, segment_length=0.065 / 40)
    q = np.zeros(43)
    q[2:] = np.linspace(0.0, 0.6, 41)       # a bent rod: tip at 0.6 rad
    v = np.array([model.sample(q, 1e-3 * k) for k in range(2000)])
    lsb = cfg.adc_lsb_v
    assert np.allclose(v / lsb, np.round(v / lsb), atol=1e-6)            # quantised to the DAQ's step
    th, bend = plate_state(q, 0.065 / 40, cfg.gauge_length)
    assert th == pytest.approx(0.6) and bend > 0
    ideal = ideal_voltages(cfg, th, bend)
    assert np.all(np.abs(v.mean(axis=0) - ideal) < 5e-3)                 # noise + drift around the ideal
    assert 0.3e-3 < np.std(np.diff(v[:, 0])) / math.sqrt(2) < 1.0e-3      # ~0.5 mV white noise per sample
    # eq 4.1's sign: the top fibre loses light as the tip bends
    q2 = q.copy()
    q2[2:] *= 1.5
    assert ideal_voltages(cfg, *plate_state(q2, 0.065 / 40, cfg.gauge_length))[0] < ideal[0] - 0.2
    with pytest.raises(ValueError, match="sensitivity"):
        StrainSensorConfig(top=FibreConfig(v0=3.0, sensitivity=0.0))


def test_strain_angle_fitted_in_free_space_tracks_the_true_tip_angle_under_load():
    cfg = default_bench()
    sweep = _free_sweep(cfg, np.arange(0.006, 0.0206, 0.0015))
    fibres = fit_strain(sweep[:, 2:4], sweep[:, 1], sweep[:, 0])
    assert fibres["top"].angle_of_voltage.report.r2 > 0.98                # eq 4.1 holds (thesis: R² > 0.98)
    assert fibres["top"].voltage_of_handle is not None
    angle = StrainAngle(fibres, ("top", "bottom"), window=10)
    # pressed on a wall across the tip's path: the tip angle departs from the free one
    wcfg = tissue_across_tip_path(cfg, 0.015, depth=0.0, tilt=math.radians(15))
    w = World(wcfg, seed=3, handle0=0.014)
    w.advance(1.0)
    errs, departures = [], []
    for d in (0.016, 0.017, 0.018):
        w.actuator.command(d, 0.005)
        w.advance(w.t + 2.0)
        for _ in range(10):
            w.advance(w.t + 2e-3)
            r = angle.update(w.strain_sensor.read())
        tr = w.truth()
        assert tr.force_magnitude > 2 * 9.80665e-3
        errs.append(r.angle - tr.tip[2])
        departures.append(tr.free_tip_angle - tr.tip[2])
        assert 0 < r.sigma < math.radians(0.5)
    assert max(abs(e) for e in errs) < math.radians(0.5)                 # thesis: 0.36°
    assert min(departures) > math.radians(2.0)                            # so it is not the free angle


def test_fusion_and_windowing():
    fibres = fit_strain(np.array([[3.0, 3.5], [2.0, 3.0], [1.0, 2.5], [0.5, 2.25]]),
                        np.array([0.0, 0.5, 1.0, 1.25]), None)
    a = StrainAngle(fibres, ("bottom", "top"), window=4)
    r = None
    for k, v in enumerate((2.0, 2.0, 2.0, 2.0)):
        r = a.update(AnalogSample(volts=(3.0, v), stamp=float(k)))
    assert r.angle == pytest.approx(0.5, abs=1e-9) and r.samples == 4
    assert a.update(AnalogSample(volts=(3.0, 2.0), stamp=3.0)).samples == 4  # repeats ignored
    phi, sig = fuse_angles(0.0, 1.0, 1.0, 1.0)
    assert phi == pytest.approx(0.5) and sig == pytest.approx(math.sqrt(0.5))
    with pytest.raises(ValueError, match="no calibrated fibre"):
        StrainAngle(fibres, ("left",))
    with pytest.raises(ValueError, match="volts must be"):
        fit_strain(np.zeros((3, 1)), np.zeros(3))

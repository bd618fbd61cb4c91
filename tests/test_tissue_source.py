"""Where the slave's tissue measurement comes from: the tissue marker, else the tip in contact,
else none (with a reason) — on the simulated bench's fast path and on its own."""
import math

import pytest

from shared.devices import TipObservation
from slave.estimation.tissue_source import CAMERA, TIP, TissueSource

DOWN = math.radians(-90.0)          # contact normal of a wall above the tip: tissue position = −y


def obs(tip_y, tissue=None, stamp=0.0, reason=None):
    return TipObservation(tip=(0.06, tip_y, 0.7), stamp=stamp, tissue=tissue, tissue_reason=reason)


def test_camera_first_then_the_tip_in_contact_with_the_learned_offset():
    src = TissueSource(DOWN, offset_tau_s=0.5)
    # tissue seen at −(y of the disc) = −0.030; the tip in contact at y = 0.025 → −0.025 along the axis
    for k in range(50):
        z = 0.002 * math.sin(k / 10)
        s = src.sample(obs(0.025 + z, tissue=-0.030 - z, stamp=k / 30), contact=True)
        assert s.source == CAMERA and s.position == pytest.approx(-0.030 - z)
    assert src.offset == pytest.approx(-0.005, abs=1e-9)
    s = src.sample(obs(0.027, stamp=2.0, reason="tissue marker hidden by the catheter"), contact=True)
    assert s.source == TIP and s.position == pytest.approx(-0.027 - 0.005)
    s = src.sample(obs(0.027, stamp=2.1, reason="tissue marker hidden by the catheter"), contact=False)
    assert s.position is None and s.source is None
    assert "hidden by the catheter" in s.reason and "not in contact" in s.reason


def test_the_tip_alone_until_the_offset_is_known_only_if_the_camera_never_saw_the_tissue():
    blind = TissueSource(DOWN)
    s = blind.sample(obs(0.025, reason="tissue marker not visible"), contact=True)
    assert s.source == TIP and s.position == pytest.approx(-0.025)
    seen = TissueSource(DOWN)
    seen.sample(obs(0.020, tissue=-0.030), contact=False)          # seen, but never together with contact
    s = seen.sample(obs(0.025, stamp=1.0, reason="tissue marker not visible"), contact=True)
    assert s.position is None and "offset not yet measured" in s.reason
    with pytest.raises(ValueError):
        TissueSource(math.nan)


def test_core_tracks_the_tissue_from_the_tip_when_the_marker_is_hidden():
    """On the simulated bench with the tissue marker out of the image, the slave in contact
    still estimates the tissue's frequency (from the tip) and says where it came from."""
    from shared.contract.targets import CommandKind, Mode
    from shared.units import GF
    from sim.config import with_overrides
    from sim.scenarios.runner import ClosedLoop
    from sim.scenarios.setup import bench_with_wall, build_slave, calibration_for, default_bench
    from sim.tissue import Sinusoid
    from sim.world import World
    cfg = with_overrides(bench_with_wall(default_bench(), 0.026), {"tissue.marker_offset": 0.2})  # off-image
    world = World(cfg, seed=0, motion=Sinusoid(amplitude=0.003, freq_hz=0.5), handle0=0.014)
    world.force_sensor.bias()
    cal = calibration_for(bench_with_wall(default_bench(), 0.026), verbose=False)   # the scenarios' (cached)
    core = build_slave(world, cfg, feedback="measured", calibration=cal, verbose=False)
    loop = ClosedLoop(world, core)
    loop.command(CommandKind.ENABLE)
    loop.run(0.3, lambda t: (Mode.HOLD, 0.0, False))
    assert core.state.tissue_source is None and "outside the image" in core.state.tissue_reason
    loop.run(14.0, lambda t: (Mode.FORCE, 20 * GF, False))
    st = core.state
    assert st.tissue_source == TIP and st.measured()["tissue_source"] == TIP
    assert st.tissue.frequency_hz == pytest.approx(0.5, rel=0.03)
    kinds = [(e.kind, e.reason) for e in loop.events if e.kind == "tissue"]
    assert kinds[0][1].startswith("no tissue measurement") and kinds[-1][1] == "tissue measured by the tip"

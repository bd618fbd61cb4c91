"""Effects of the plant that the slave does not model, each against an analytic or independent
expectation written here: the smooth (Dahl-type) wire hysteresis, stick-slip of the body along
the sheath, wear of the actuation, Hunt-Crossley soft tissue, contact on the side of the rigid
tip, the out-of-plane bending the camera sees foreshortened, the force sensor's thermal drift."""
import math

import numpy as np
import pytest

from shared.units import GF
from sim.actuation import WireChain, joint_weights
from sim.config import ActuationConfig, ForceSensorConfig, TissueConfig, load_bench_config, with_overrides
from sim.force_sensor import ForceSensorModel
from sim.rod import Rod, dead_load
from sim.soft_tissue import SoftTissueContact
from sim.world import World, build_rod, free_tip_pose

from _moment_balance import moment_imbalance

# a bare chain: no play, no capstan friction or drag, no creep, short lags (each effect alone)
BARE = {"actuation.play_base_mm": 0.0, "actuation.play_tip_mm": 0.0, "actuation.wire_friction": 0.0,
        "actuation.wire_drag_s": 0.0, "actuation.creep_frac": 0.0, "actuation.lag_s": 0.005,
        "actuation.tip_lag_s": 0.005, "actuation.slack_mm": 0.0}


def _chain(overrides, d0=0.0):
    cfg = with_overrides(load_bench_config(), {**BARE, **overrides})
    rod = build_rod(cfg)
    return cfg.actuation, WireChain(cfg.actuation, rod.s_joint, joint_weights(rod.s_joint, rod.cell, cfg.catheter),
                                    cfg.catheter.flex_length, d0=d0)


def _map_deg(act: ActuationConfig, u_mm: float, slack_mm: float = 0.0) -> float:
    """Eq 3.12's form, written out here: Φ = a((u − slack + 1)^b − 1), deg."""
    return act.map_gain_deg * ((max(u_mm - slack_mm, 0.0) + 1.0) ** act.map_exponent - 1.0)


def _ramp(chain, d_from, d_to, seconds, dt=0.002, hold=0.2):
    n = int(round(seconds / dt))
    for k in range(1, n + 1):
        chain.step(d_from + (d_to - d_from) * k / n, dt)
    for _ in range(int(round(hold / dt))):
        chain.step(d_to, dt)


def test_wire_hysteresis_has_exponential_branches_not_a_power_law():
    big_h, delta = 0.8, 1.5                                      # mm
    act, chain = _chain({"actuation.wire_hysteresis_mm": big_h, "actuation.wire_hysteresis_travel_mm": delta})
    _ramp(chain, 0.0, 0.016, 4.0)
    w_top = float(chain.wire) * 1e3
    h_top = big_h * (1 - math.exp(-w_top / delta))               # h saturating toward +H from 0
    assert math.degrees(float(chain.free_tip_angle())) == pytest.approx(_map_deg(act, w_top - h_top), rel=1e-9)
    for d_mm in (14.0, 11.0):                                   # released: h relaxes toward −H
        _ramp(chain, float(chain.wire), d_mm * 1e-3, 2.0)
        w = float(chain.wire) * 1e3
        h = -big_h + (h_top + big_h) * math.exp(-(w_top - w) / delta)
        assert math.degrees(float(chain.free_tip_angle())) == pytest.approx(_map_deg(act, w - h), rel=1e-9)
    # switched off, the bare chain is the map itself
    act0, plain = _chain({})
    _ramp(plain, 0.0, 0.016, 4.0)
    assert math.degrees(float(plain.free_tip_angle())) == pytest.approx(_map_deg(act0, float(plain.wire) * 1e3), rel=1e-9)


def test_sheath_stick_slip_jumps_by_the_static_kinetic_difference():
    b, r, sh = 1.0, 2.0, 0.5                                    # kinetic half-width mm, static ratio, shortening
    act, chain = _chain({"actuation.sheath_play_mm": b, "actuation.sheath_static_ratio": r,
                         "actuation.shortening": sh})
    dt = 0.002
    slips, targets = [], []
    for k in range(1, 4001):                                    # wire to 16 mm, slowly
        chain.step(0.016 * k / 4000, dt)
        slips.append(float(chain.slip0) * 1e3)
        targets.append(-sh * float(chain.wire) * 1e3)
    slips, targets = np.array(slips), np.array(targets)
    # independent staircase: stuck at x until the target is r·b below it, then x = target + b
    x, expect = 0.0, []
    for t in targets:
        if x - t >= r * b:
            x = t + b
        expect.append(x)
    step_tol = sh * 0.016e3 / 4000 * 1.01                      # one step's target change
    assert np.max(np.abs(slips - np.array(expect))) <= step_tol
    jumps = np.abs(np.diff(slips))
    jumps = jumps[jumps > 10 * step_tol]
    assert len(jumps) >= 3 and np.allclose(jumps, (r - 1) * b, atol=step_tol)
    assert np.all(np.abs(slips - targets) <= r * b + step_tol)
    # spread over 6 contacts along the sheath the jumps are smaller and more frequent
    _, many = _chain({"actuation.sheath_play_mm": b, "actuation.sheath_static_ratio": r,
                      "actuation.shortening": sh, "actuation.sheath_elements": 6})
    s6 = []
    for k in range(1, 4001):
        many.step(0.016 * k / 4000, dt)
        s6.append(float(many.slip0) * 1e3)
    j6 = np.abs(np.diff(s6))
    j6 = j6[j6 > 10 * step_tol]
    assert len(j6) > 2 * len(jumps) and j6.max() < 0.5 * (r - 1) * b


def test_wear_widens_the_dead_band_with_the_wire_travel():
    rate, age = 1.0, 1.0                                        # mm per m of travel, m
    act, chain = _chain({"actuation.wear_slack_mm_per_m": rate, "actuation.wear_age_m": age})
    assert math.degrees(float(chain.free_tip_angle())) == 0.0
    _ramp(chain, 0.0, 0.015, 2.0)
    first = math.degrees(float(chain.free_tip_angle()))
    assert first == pytest.approx(_map_deg(act, float(chain.wire) * 1e3, rate * (age + float(chain.wire))), rel=1e-6)
    travel = float(chain.wire)
    for _ in range(10):                                         # ten strokes 15 → 5 → 15 mm: 0.2 m of travel
        _ramp(chain, float(chain.wire), 0.005, 0.5)
        travel += 0.015 - float(chain.wire)
        _ramp(chain, float(chain.wire), 0.015, 0.5)
        travel += float(chain.wire) - 0.005
    worn = math.degrees(float(chain.free_tip_angle()))
    assert float(chain.travel) == pytest.approx(travel, rel=1e-3)
    assert worn == pytest.approx(_map_deg(act, float(chain.wire) * 1e3, rate * (age + travel)), rel=1e-3)
    assert worn < first - 1.0                                  # the same knob bends the tip less


def _tissue(**kw):
    return TissueConfig(point=(0.0, 0.0), normal=(0.0, -1.0), model="soft", **kw)


def test_soft_tissue_force_depth_law_and_its_jacobian():
    t = _tissue(stiffness=100.0, damping=0.5, soft_exponent=1.5, soft_depth_mm=2.0)
    c = SoftTissueContact(t)
    c.begin(0.0, 0.004)
    k = 100.0 / (1.5 * 0.002 ** 0.5)                           # n K p_r^(n−1) = 100 N/m
    for depth in (0.5e-3, 2e-3, 4e-3):                          # static (p_prev = p): F = K p^1.5
        c._p_prev = depth
        f, _ = c.load(np.array([0.0, depth]))                   # the wall's normal is −y: depth = +y
        assert -f[1] == pytest.approx(k * depth ** 1.5, rel=1e-12)
    c._p_prev = 0.002                                           # tangent stiffness 0.1 N/mm at 2 mm
    f1 = -c.load(np.array([0.0, 0.00201]))[0][1]
    f0 = -c.load(np.array([0.0, 0.00199]))[0][1]
    lam = 0.5 / 0.002 ** 1.5
    expected_slope = 100.0 + lam * 0.002 ** 1.5 / 0.004         # + Λ pⁿ/Δt from the rate term
    assert (f1 - f0) / 2e-5 == pytest.approx(expected_slope, rel=1e-3)
    c._p_prev = 0.001                                           # moving in: damping Λ pⁿ ṗ
    p = 0.0015
    f = -c.load(np.array([0.0, p]))[0][1]
    assert f == pytest.approx(k * p ** 1.5 + lam * p ** 1.5 * (p - 0.001) / 0.004, rel=1e-12)
    for anchor in (None, 0.0004):                               # stuck and sliding: ∂F/∂P by differences
        c._anchor = anchor
        p0 = np.array([0.0003, 0.0015])
        _, jac = c.load(p0)
        num = np.column_stack([(c.load(p0 + e)[0] - c.load(p0 - e)[0]) / 2e-8 for e in np.eye(2) * 1e-8])
        assert np.allclose(jac, num, rtol=1e-5, atol=1e-3)


def test_soft_tissue_in_the_world_settles_on_its_force_depth_law():
    base = load_bench_config()
    cfg = with_overrides(base, {"tissue.model": "soft", "force_sensor.noise_n": 0.0})
    world = World(cfg, seed=0, handle0=0.014)                  # the default wall: touched at 15 mm
    world.actuator.command(0.019, 0.005)
    world.advance(3.0)
    tr = world.truth()
    assert tr.in_contact and tr.converged
    c = world.contact
    depth = float((c.surface_point() - np.array(tr.tip[:2])) @ c.n)
    n, p_r = cfg.tissue.soft_exponent, cfg.tissue.soft_depth_mm * 1e-3
    k = cfg.tissue.stiffness / (n * p_r ** (n - 1))
    assert float(np.array(tr.contact_force) @ c.n) == pytest.approx(k * depth ** n, rel=1e-3)
    linear = World(base, seed=0, handle0=0.014)
    linear.actuator.command(0.019, 0.005)
    linear.advance(3.0)
    assert tr.force_magnitude != pytest.approx(linear.truth().force_magnitude, rel=0.02)


def test_rod_with_a_load_on_the_side_of_its_rigid_tip_balances_moments():
    rod = Rod(0.065, 2e-3, 40, tip_length=0.015, base_rot_stiffness=0.2, base_slip_stiffness=300.0)
    alpha = np.full(41, 0.015)
    sol = rod.solve(alpha, None, side_load=dead_load(0.05, -0.25))
    assert sol.converged
    q = sol.q
    m_bend = rod.k_joint * (np.diff(q[1:]) - alpha)
    pts = rod.centerline(q)
    r = pts[-2] - pts[:41]                                      # the force acts at the joint before the rigid tip
    m_force = r[:, 0] * -0.25 - r[:, 1] * 0.05
    assert np.max(np.abs(m_bend - m_force)) < 1e-7 * np.max(np.abs(m_force))
    assert np.allclose(rod.tip_base(q), pts[-2])
    assert np.allclose(sol.side_force, [0.05, -0.25])


def test_side_contact_loads_the_proximal_end_of_a_tip_lying_on_the_tissue():
    base = with_overrides(load_bench_config(), {"tissue.side_contact": True, "force_sensor.noise_n": 0.0})
    pose = free_tip_pose(base, 0.012)
    tipdir = np.array([math.cos(pose[2]), math.sin(pose[2])])
    n = np.array([tipdir[1], -tipdir[0]])                       # normal across the tip, toward its outer side
    point = pose[:2] + 0.002 * n                                # the surface 2 mm into both ends of the tip
    cfg = with_overrides(base, {"tissue.point": point.tolist(), "tissue.normal": n.tolist()})
    world = World(cfg, seed=0, handle0=0.012)
    world.advance(2.0)
    tr = world.truth()
    assert tr.converged and tr.in_contact
    fs = np.array(tr.side_force)
    fp = np.array(tr.contact_force) - fs
    pen_p = float((point - tr.centerline[-1]) @ n)
    pen_q = float((point - tr.centerline[-2]) @ n)
    k = cfg.tissue.stiffness
    assert pen_q > 0                                            # the side touches (the end may lift off)
    assert float(fs @ n) == pytest.approx(k * pen_q, rel=1e-3)   # static: the spring alone
    assert float(fp @ n) == (pytest.approx(k * pen_p, rel=1e-3) if pen_p > 0 else 0.0)
    assert moment_imbalance(tr, cfg.catheter) < 1e-6
    wrench = world.force_sensor.read()                         # the sensor carries both contacts
    world.force_sensor.bias()
    assert abs(math.hypot(wrench.fx, wrench.fy) - tr.force_magnitude) < 5 * GF


def test_out_of_plane_bending_is_seen_foreshortened():
    beta = 20.0
    cfg = with_overrides(load_bench_config(), {"camera.out_of_plane_deg": beta, "camera.marker_noise_px": 0.0,
                                               "tissue.point": [0.0, 1.0]})
    world = World(cfg, seed=0, handle0=0.017)
    world.advance(0.2)
    tr = world.truth()
    d = np.subtract(tr.markers["distal"], tr.markers["proximal"])
    seen_angle = math.atan2(d[1] * math.cos(math.radians(beta)), d[0])
    obs = world.tracker.latest()
    assert obs.tip[2] == pytest.approx(seen_angle, abs=1e-9)
    assert abs(obs.tip[2] - tr.tip[2]) > math.radians(1.0)     # the true angle is not what it sees
    from slave.vision import track_markers
    bgr, _ = world.render()
    seen = track_markers(bgr, cfg.camera.mm_per_px, cfg.camera.base_px)
    dm = np.subtract(seen["distal_mm"], seen["proximal_mm"])
    assert math.atan2(dm[1], dm[0]) == pytest.approx(seen_angle, abs=math.radians(0.2))
    for name in ("proximal", "distal"):
        x, y = tr.markers[name]
        assert np.allclose(np.array(seen[f"{name}_mm"]) * 1e-3, [x, y * math.cos(math.radians(beta))], atol=2e-5)


def test_force_sensor_bias_drifts_thermally_with_its_time_constant():
    sigma, tau = 0.05, 10.0
    cfg = ForceSensorConfig(resolution_n=0.0, noise_n=0.0, bias_n=0.0, drift_n_per_s=0.0,
                            thermal_drift_n=sigma, thermal_tau_s=tau)
    model = ForceSensorModel(cfg, np.random.default_rng(7))
    ref = np.random.default_rng(7)
    ref.normal(0.0, 0.0, 3)                                     # the start-up offset's draw
    amplitude = ref.normal(0.0, sigma, 3)
    for t in (0.0, 5.0, 10.0, 60.0):
        r = model.sample(np.array([0.1, -0.2]), t)
        drift = amplitude * (1 - math.exp(-t / tau))
        assert np.allclose(r, [0.1 + drift[0], -0.2 + drift[1], drift[2]], atol=1e-12)
    model.tare()                                                # at t = 60 s
    r = model.sample(np.array([0.1, -0.2]), 80.0)           # the same load: only the drift since
    assert np.allclose(r, amplitude * (math.exp(-60 / tau) - math.exp(-80 / tau)), atol=1e-12)
    off = ForceSensorModel(ForceSensorConfig(resolution_n=0.0, noise_n=0.0, bias_n=0.0, drift_n_per_s=0.0),
                           np.random.default_rng(7))
    assert np.allclose(off.sample(np.zeros(2), 60.0), 0.0)

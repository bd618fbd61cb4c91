"""Beating-heart pieces: the phase-indexed repetitive correction, the compensation supervisor,
beat-to-beat rate variability, the estimate-validity metric and the oracle's envelope."""
import math
import subprocess
import sys

import numpy as np
import pytest

from shared import metrics as M
from shared.units import GF, MM
from slave.config import Compensation
from slave.control.compensation import CompensationSupervisor
from slave.control.repetitive import PhaseCorrection
from sim.tissue import BeatToBeatRate, FrequencyStep, StepRate


def test_repetitive_correction_cancels_a_periodic_force_error_through_a_delay():
    # plant: force = F0 + g·u(t − τ) + d(t), d a two-harmonic periodic disturbance (analytic)
    f, tau, g, dt = 1.2, 0.12, 2.0, 1 / 30.0
    corr = PhaseCorrection(harmonics=3, gain=1.0, leak=0.0, max_harmonic_hz=4.0, max_amplitude=1.0)
    hist: list[tuple[float, float]] = []

    def d(t):
        return 0.08 * math.sin(2 * math.pi * f * t) + 0.05 * math.cos(4 * math.pi * f * t + 0.3)

    errs = []
    for i in range(int(40 / dt)):
        t = i * dt
        theta = (2 * math.pi * f * t) % (2 * math.pi)
        hist.append((t, corr.value(theta, f)))
        u_late = np.interp(t - tau, [h[0] for h in hist], [h[1] for h in hist])
        e = -(g * u_late + d(t))  # F_ref − F with F_ref = F0
        corr.update(t, e, theta, f, lambda fk: tau)
        errs.append(e)
    errs = np.asarray(errs)
    first, last = errs[: int(3 / dt)], errs[-int(5 / dt):]
    assert np.sqrt(np.mean(last ** 2)) < 0.01 * np.sqrt(np.mean(first ** 2))


def test_repetitive_correction_is_bounded_and_skips_harmonics_beyond_its_band():
    corr = PhaseCorrection(harmonics=4, gain=50.0, leak=0.0, max_harmonic_hz=2.5, max_amplitude=0.2)
    assert corr.active(1.2) == 2
    for i in range(2000):
        corr.update(i * 0.01, 1.0, 0.3 * i, 1.2, lambda fk: 0.1)
    assert sum(corr.amplitudes) <= 0.2 + 1e-12
    assert corr.amplitudes[2] == corr.amplitudes[3] == 0.0
    # the rate rises so that 2·f leaves the band: the second harmonic is frozen, not forgotten
    corr = PhaseCorrection(harmonics=4, gain=1.0, leak=0.0, max_harmonic_hz=2.5, max_amplitude=100.0)
    for i in range(200):
        corr.update(i * 0.01, 1.0, 0.3 * i, 1.2, lambda fk: 0.1)
    second = corr.amplitudes[1]
    assert second > 0.0
    for i in range(200, 300):
        corr.update(i * 0.01, 1.0, 0.3 * i, 1.3, lambda fk: 0.1)
    assert corr.active(1.3) == 1 and corr.amplitudes[1] == pytest.approx(second)


def test_supervisor_waits_for_lock_measures_the_pid_ripple_halves_a_worse_feedforward_then_stops_it():
    cfg = Compensation(reference_s=2.0, review_s=2.0, ramp_s=0.5)
    sup = CompensationSupervisor(cfg)
    assert sup.decide(0.0, False, 1.0).scale == 0.0
    t = 0.0
    while sup.reference_rms is None:  # reference: PID alone, 1 gf RMS
        assert sup.decide(t, True, 1.0).scale == 0.0
        sup.observe(t, GF * math.sqrt(2) * math.sin(7 * t))
        t += 0.01
    assert 2.0 <= t < 2.1
    assert sup.reference_rms == pytest.approx(GF, rel=0.1)
    assert sup.decide(t, True, 1.0).scale == 1.0
    while t < 5.5:  # compensated ripple 3x worse
        sup.observe(t, 3 * GF * math.sqrt(2) * math.sin(7 * t))
        d = sup.decide(t, True, 1.0)
        t += 0.01
    assert d.scale == 0.5 and "did not go below 1.05 × the PID-only" in d.reason
    while t < 7.6:  # still worse at half scale at the next review: off
        sup.observe(t, 3 * GF * math.sqrt(2) * math.sin(7 * t))
        d = sup.decide(t, True, 1.0)
        t += 0.01
    assert d.scale == 0.0 and "compensation off" in d.reason
    # beyond what the actuator follows: scaled by the residual gain
    sup2 = CompensationSupervisor(Compensation(reference_s=0.0, min_residual_gain=0.5))
    d2 = sup2.decide(0.0, True, 0.25)
    assert d2.scale == pytest.approx(0.5) and "follows only" in d2.reason


def test_beat_to_beat_rate_varies_each_beat_within_its_spread_and_keeps_the_phase_continuous():
    base = StepRate(0.9, 1.4, 10.0)
    r = BeatToBeatRate(base, 0.1, seed=2)
    t = np.linspace(0.0, 20.0, 400001)
    ph, f = r.cycles(t), r.frequency(t)
    assert np.all(np.diff(ph) >= 0) and np.max(np.abs(np.diff(ph))) < 1e-3
    fb = base.frequency(t)
    assert np.all(f >= fb / 1.1 - 1e-9) and np.all(f <= fb / 0.9 + 1e-9)
    assert np.std(f[t < 10] / 0.9) > 0.03  # it does vary
    # the instantaneous rate is the phase's derivative, except at the beat boundaries
    slope = np.gradient(ph, t)
    assert np.median(np.abs(slope - f)) < 1e-6
    m = FrequencyStep(0.9, 1.4, 10.0, 5e-3, "cardiac", beat_spread=0.1, seed=2)
    assert m.to_spec()["beat_spread"] == 0.1
    with pytest.raises(ValueError, match="spread"):
        BeatToBeatRate(base, 0.6)


def test_estimate_valid_frac_counts_invalid_estimates():
    est = np.array([1.0, np.nan, 2.0, np.nan])
    assert M.estimate_valid_frac(est) == 0.5
    out = M.force_control_metrics(np.arange(4.0), np.full(4, 20 * GF), 20 * GF, est, np.arange(4.0))
    assert out["force_est_valid_frac"] == 0.5
    assert out["force_est_rmse_gf"] == pytest.approx(np.sqrt((( 1 - 20 * GF) ** 2 + (2 - 20 * GF) ** 2) / 2) / GF)
    assert {"force_est_valid_frac", "fti_ratio_equal_mean"} <= set(M.KEYS)


def test_oracle_drives_the_bench_only_within_the_slave_envelope():
    from sim.scenarios.oracle import simulate
    from sim.scenarios.setup import bench_with_wall, default_bench
    from sim.tissue import Sinusoid
    cfg = bench_with_wall(default_bench(), 0.026)
    n = 501
    wild = 0.010 + 0.02 * np.sign(np.sin(np.arange(n) * 0.05))  # asks for -10..30 mm, jumping
    t, f, h = simulate(cfg, Sinusoid(5e-3, 1.0), wild, 0.0, 0.0, 1.0)
    assert h.min() >= 0.0 and h.max() <= 21 * MM + 1e-12
    assert np.max(np.abs(np.diff(h))) / 0.01 <= 20 * MM * (1 + 1e-9)
    assert np.all(np.isfinite(f))


def test_limits_cli_rejects_bad_input_with_one_line():
    p = subprocess.run([sys.executable, "-m", "sim.cli", "limits", "--freq", "0", "--json"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--freq" in p.stderr and "Traceback" not in p.stderr


def test_report_windows_per_script_step_against_analytic_forces():
    from master.report import SETTLE_S, phase_windows
    t = np.arange(0.0, 30.0, 0.002)
    phases = {"contact": 3.0, "compensation": 9.0, "fixed": 19.0, "release": 24.0}
    f = np.where(t < 9.0, 20.0 + 6.0 * np.sin(2 * np.pi * 1.2 * t),
                 np.where(t < 19.0, 20.0 + 2.0 * np.sin(2 * np.pi * 1.2 * t), np.where(t < 24.0, 5.0, 0.0)))
    s = {"t": t, "force_measured": f * GF, "force_estimate": np.full_like(t, np.nan)}
    w = phase_windows(s, phases, 20.0)
    assert w["contact"]["rms_error_gf"] == pytest.approx(6.0 / math.sqrt(2), rel=1e-2)
    assert w["compensation"]["rms_error_gf"] == pytest.approx(2.0 / math.sqrt(2), rel=1e-2)
    assert w["contact"]["max_force_gf"] == pytest.approx(26.0, abs=0.01)
    assert w["compensation"]["in_band_frac"] == 1.0 and w["compensation"]["mean_force_gf"] == pytest.approx(20.0, abs=0.05)
    assert w["fixed"]["mean_force_gf"] == pytest.approx(5.0) and w["fixed"]["in_band_frac"] == 0.0
    assert w["fixed"]["duration_s"] == pytest.approx(5.0 - SETTLE_S, abs=0.01)


def test_indentation_ripple_is_the_periodic_part_as_a_force_error():
    """δ = δ0 + a·sin(2πft) + drift-free: the one-period mean removes δ0 exactly, so the error
    is −k·a·sin(2πft) (more indentation, more force: a negative force error)."""
    from slave.control.compensation import IndentationRipple
    r = IndentationRipple(stiffness=100.0)
    f, a = 1.3, 0.4e-3
    got, want = [], []
    for t in np.arange(0.0, 5.0, 1.0 / 30.0):
        e = r.error(float(t), 2.0e-3 + a * math.sin(2 * math.pi * f * t), f)
        if e is not None:
            got.append(e)
            want.append(-100.0 * a * math.sin(2 * math.pi * f * t))
    assert len(got) > 100
    assert np.max(np.abs(np.array(got) - np.array(want))) < 0.02 * 100.0 * a
    with pytest.raises(ValueError, match="stiffness"):
        IndentationRipple(0.0)


def test_tissue_sample_carries_the_indentation_only_in_contact():
    from shared.devices import TipObservation
    from slave.estimation.tissue_source import TissueSource
    src = TissueSource(-math.pi / 2)          # axis −y: along = −y
    obs = TipObservation(tip=(0.05, 0.021, 0.7), stamp=1.0, tissue=-0.019)
    assert src.sample(obs, contact=False).indentation is None
    s = src.sample(obs, contact=True)
    assert s.stamp == 1.0
    assert s.indentation == pytest.approx(-0.019 - (-0.021))


def test_scheduled_gains_follow_the_heart_rate_between_the_anchors_and_hold_beyond():
    from slave.control.force import scheduled_gains
    c = Compensation(gain_schedule_hz=(0.5, 0.6), kp_schedule=(2.0, 0.125), ki_schedule=(0.5, 0.25))
    assert scheduled_gains(1.0, 10.0, 0.3, c) == pytest.approx((2.0, 5.0))
    assert scheduled_gains(1.0, 10.0, 0.55, c) == pytest.approx((1.0625, 3.75))
    assert scheduled_gains(1.0, 10.0, 2.0, c) == pytest.approx((0.125, 2.5))
    assert scheduled_gains(1.0, 10.0, math.nan, c) == (1.0, 10.0)
    assert scheduled_gains(1.0, 10.0, 1.0, Compensation(gain_schedule_hz=(), kp_schedule=(), ki_schedule=())) == (1.0, 10.0)


@pytest.mark.parametrize("bad", [{"compensation.gain_schedule_hz": [0.6, 0.5]},
                                 {"compensation.kp_schedule": [1.0]},
                                 {"compensation.ki_schedule": [-1.0, 1.0]}])
def test_gain_schedule_is_refused_when_malformed(bad):
    from slave.config import SlaveConfig, with_overrides
    with pytest.raises(ValueError, match="schedule"):
        with_overrides(SlaveConfig(), bad)


def test_scheduled_force_gains_cut_the_ripple_on_a_slow_heart_against_the_pids_own():
    """Cardiac wall at 0.5 Hz, 5 mm, with respiration, estimated feedback: the schedule's gains
    (more proportional, less integral action at this rate) leave less force error than the
    PID's own gains under the same compensation (the simulator's true force)."""
    from sim.scenarios import run_scenario
    common = ["tissue.freq_hz=0.5", "tissue.amplitude_mm=5", "feedback=estimated", "compensation=on",
              "baseline=off", "duration_s=30", "eval_s=18"]
    scheduled = run_scenario("cardiac", common)
    own = run_scenario("cardiac", [*common, "slave.compensation.gain_schedule_hz=[]",
                                   "slave.compensation.kp_schedule=[]", "slave.compensation.ki_schedule=[]"])
    # measured 0.94-0.95 of the PID's own over seeds 0-2; without the schedule it is 1 by construction
    assert scheduled["rms_error_gf"] < 0.97 * own["rms_error_gf"]
    assert scheduled["in_band_frac"] >= 0.95 and scheduled["max_force_gf"] <= 40.0

"""The handle→tip response (``slave.estimation.response``) against independent references:
closed-form lag responses and a linear system simulated by scipy."""
import math

import numpy as np
import pytest
from scipy import signal

from slave.estimation.response import HandleResponse


def test_simulate_at_frame_rate_matches_the_closed_form_ramp_response():
    """A first-order lag fed a ramp r·t from rest: y = r·(t − T(1 − e^(−t/T))); the simulation,
    stepped at the camera's 33 ms, is exact at the samples (first-order hold)."""
    T, r = 0.11, 0.02
    t = np.arange(0.0, 2.0, 1 / 30)
    y = HandleResponse(lag_s=T).simulate(t, r * t)
    assert y == pytest.approx(r * (t - T * (1 - np.exp(-t / T))), abs=1e-12)


def test_tip_lag_of_a_ramp_in_the_map_output_is_exact_at_any_step():
    T, r = 0.035, 1.5  # rad/s of map output
    t = np.concatenate([[0.0], np.cumsum(np.random.default_rng(0).uniform(0.005, 0.05, 60))])
    phi = HandleResponse(tip_lag_s=T).tip_angles(t, r * t)
    assert phi == pytest.approx(r * (t - T * (1 - np.exp(-t / T))), abs=1e-12)


def test_transfer_and_delay_include_the_tip_lag():
    base = HandleResponse(lag_s=0.1, creep_frac=0.4, creep_s=2.0, dead_time_s=0.01)
    with_tip = HandleResponse(lag_s=0.1, creep_frac=0.4, creep_s=2.0, dead_time_s=0.01, tip_lag_s=0.04)
    f = 1.0
    assert with_tip.transfer(f) == pytest.approx(base.transfer(f) / (1 + 2j * math.pi * f * 0.04))
    assert with_tip.delay(0.0) == pytest.approx(base.delay(0.0) + 0.04)
    assert HandleResponse.from_dict(with_tip.to_dict()) == with_tip


def test_fit_recovers_lag_creep_dead_time_and_tip_lag_from_frames_of_a_scipy_simulation():
    """The plant: the response's transfer function (lag, creep, tip lag) simulated by
    scipy.signal.lsim at 1 kHz on a smooth knob record, with a dead time, seen by a 30 fps
    camera with 0.2° of noise; the map is linear (1 rad per 25 mm)."""
    lag, beta, creep, dead, tip = 0.11, 0.45, 2.2, 0.02, 0.035
    k = 1.0 / 0.025
    fine = np.arange(0.0, 40.0, 1e-3)
    d = 0.015 + 0.002 * np.sin(2 * math.pi * 0.3 * fine) + 0.0015 * np.sin(2 * math.pi * 1.1 * fine + 0.4) \
        + 0.001 * np.tanh(5 * np.sin(2 * math.pi * 0.13 * fine))  # the stage moves, it never jumps
    s = signal.TransferFunction  # d_eff/d = ((1-β)/(1+sT) + β/((1+sT)(1+sTc))), then 1/(1+sTtip)
    num = np.polymul([(1 - beta) * creep, 1.0], [1.0])
    den = np.polymul(np.polymul([lag, 1.0], [creep, 1.0]), [tip, 1.0])
    dev = d - d[0]
    _, y, _ = signal.lsim(s(num, den), dev, fine)
    phi_fine = k * (d[0] + y)
    frames = np.arange(0.0, 40.0, 1 / 30)  # from rest, as the model starts
    rng = np.random.default_rng(1)
    phi = np.interp(frames - dead, fine, phi_fine) + rng.normal(0.0, math.radians(0.2), frames.size)
    handle = np.interp(frames, fine, d)
    got = HandleResponse.fit(frames, handle, phi, lambda de: k * de)
    assert got.lag_s == pytest.approx(lag, rel=0.15)
    assert got.creep_frac == pytest.approx(beta, abs=0.05)
    assert got.creep_s == pytest.approx(creep, rel=0.2)
    # through a linear map a dead time and the tip lag look alike: their sum and the response
    # they give are what the record fixes (the play between them separates them on the bench)
    assert got.tip_lag_s + got.dead_time_s == pytest.approx(tip + dead, abs=0.01)
    truth = HandleResponse(lag_s=lag, creep_frac=beta, creep_s=creep, dead_time_s=dead, tip_lag_s=tip)
    for f in (0.3, 1.1):  # the record's frequencies
        assert abs(got.transfer(f) - truth.transfer(f)) < 0.02 * abs(truth.transfer(f))
    assert got.fit_rmse == pytest.approx(math.radians(0.2), rel=0.2)

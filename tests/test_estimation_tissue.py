"""Tissue-motion estimation against the simulator's motion truth (sim.tissue)."""
import math

import numpy as np
import pytest

from sim.scenarios import metrics as M
from sim.tissue import Cardiac, FrequencyStep, RespirationHeartbeat, Sinusoid
from slave.estimation.tissue import DirectionChangeEstimator, TissueMotionEstimator

FPS = 30.0


def feed(motion, seconds, noise=6e-5, seed=0, est=None):
    rng = np.random.default_rng(seed)
    est = est or TissueMotionEstimator()
    ts = np.arange(0.0, seconds, 1.0 / FPS)
    out = [est.update(float(motion.position(t)) + rng.normal(0, noise), float(t)) for t in ts]
    return est, ts, out


@pytest.mark.parametrize("f", [0.25, 0.37, 0.6])
def test_kalman_locks_onto_the_frequency_of_a_sinusoid(f):
    est, ts, out = feed(Sinusoid(0.005, f), 25.0)
    fe = np.array([o.frequency_hz for o in out])
    assert abs(np.mean(fe[ts > 15]) - f) / f < 0.01
    assert out[-1].confidence > 0.5
    assert out[-1].amplitude == pytest.approx(0.005, rel=0.1)


def test_prediction_over_the_actuation_delay_beats_holding_the_last_value():
    m = Sinusoid(0.005, 0.37)
    est, ts, out = feed(m, 20.0)
    tau = 0.3
    errs, hold = [], []
    for t in np.arange(20.0, 26.0, 1.0 / FPS):
        z = float(m.position(t))
        errs.append(est.predict(t + tau) - float(m.position(t + tau)))
        hold.append(z - float(m.position(t + tau)))
        est.update(z, float(t))
    assert np.sqrt(np.mean(np.square(errs))) < 0.3e-3          # m
    assert np.sqrt(np.mean(np.square(errs))) < 0.2 * np.sqrt(np.mean(np.square(hold)))


def test_frequency_step_is_followed_within_two_cycles():
    m = FrequencyStep(0.30, 0.45, 30.0, 0.005)
    est, ts, out = feed(m, 60.0)
    fe = np.array([o.frequency_hz for o in out])
    assert M.resync_cycles(ts, fe, 30.0, 0.45) <= 2.0
    assert abs(np.mean(fe[ts > 50]) - 0.45) / 0.45 < 0.03
    assert abs(np.mean(fe[(ts > 20) & (ts < 30)]) - 0.30) / 0.30 < 0.03


def test_direction_change_estimator_on_an_asymmetric_cardiac_wave():
    m = Cardiac(amplitude=0.004, freq_hz=0.8)
    dc = DirectionChangeEstimator()
    for t in np.arange(0.0, 20.0, 1.0 / FPS):
        dc.update(float(m.position(t)), float(t))
    assert dc.frequency_hz == pytest.approx(0.8, rel=0.03)
    assert dc.cycles >= 10


def test_bad_measurement_is_a_value_error():
    with pytest.raises(ValueError, match="finite"):
        TissueMotionEstimator().update(math.nan, 0.0)


def test_a_filter_far_from_the_motions_rate_re_locks_from_the_periods():
    # 10 s at 0.2 Hz make the filter sure of 0.2 Hz; then the wall beats at 1.2 Hz: the
    # periods alone would move ω a few % of the gap per beat (about 24 cycles to settle)
    m = FrequencyStep(0.2, 1.2, 10.0, 0.005)
    est, ts, out = feed(m, 25.0)
    fe = np.array([o.frequency_hz for o in out])
    assert est.relocks == 1
    assert M.resync_cycles(ts, fe, 10.0, 1.2) <= 3.0
    late = ts > 15
    assert abs(np.mean(fe[late]) - 1.2) / 1.2 < 0.01
    assert np.sqrt(np.mean(np.square([o.position - float(m.position(t)) for o, t in zip(np.array(out)[late], ts[late])]))) < 0.3e-3


@pytest.mark.parametrize("amplitude_mm", [3.0, 4.0, 5.0])
@pytest.mark.parametrize("f", [1.0, 1.5, 2.0])
def test_a_cardiac_wall_at_heart_rates_is_locked_from_the_start(f, amplitude_mm):
    # from its 0.4 Hz guess the EKF alone can settle on its lower clamp (5 mm at 1.5 Hz did)
    est, ts, out = feed(Cardiac(amplitude=amplitude_mm * 1e-3, freq_hz=f), 20.0)
    fe = np.array([o.frequency_hz for o in out])
    assert abs(np.mean(fe[ts > 10]) - f) / f < 0.03


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_beat_to_beat_variability_does_not_re_lock_a_locked_filter(seed):
    m = FrequencyStep(1.2, 1.2, 1.0, 0.005, waveform="cardiac", beat_spread=0.1, seed=seed)
    est, ts, out = feed(m, 30.0, seed=seed)
    assert est.relocks <= 1  # the start (from the 0.4 Hz guess) may take one
    fe = np.array([o.frequency_hz for o in out])
    assert abs(np.mean(fe[ts > 10]) - 1.2) / 1.2 < 0.03


@pytest.mark.parametrize("f", [0.8, 1.2, 1.6])
def test_a_breathing_cardiac_wall_gives_its_heart_rate_within_one_percent(f):
    # a one-harmonic model reads a cardiac wave's rate 1-2 % off; the second harmonic, on its
    # slow walk, takes the waveform's asymmetry out of the phase
    m = RespirationHeartbeat(heart_amplitude=5e-3, heart_hz=f, resp_amplitude=2e-3, resp_hz=0.2)
    est, ts, out = feed(m, 40.0)
    fe = np.array([o.frequency_hz for o in out])
    late = ts > 30
    assert abs(np.mean(fe[late]) - np.mean(m.frequency(ts[late]))) / f < 0.01


def test_a_cardiac_rate_step_is_followed_within_four_cycles():
    m = FrequencyStep(0.9, 1.4, 20.0, 0.005, waveform="cardiac")
    est, ts, out = feed(m, 40.0)
    fe = np.array([o.frequency_hz for o in out])
    assert M.resync_cycles(ts, fe, 20.0, 1.4) <= 4.0

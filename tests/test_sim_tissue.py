"""Tissue motions: amplitude, rate, phase continuity and derivatives, checked against
analytic expressions and independent measurements of the traces (zero crossings, spectra,
finite differences)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.tissue import (
    CARDIAC_KEYPOINTS,
    Cardiac,
    Fixed,
    FrequencyStep,
    HeartRateVariability,
    MOTIONS,
    Ramp,
    RespirationHeartbeat,
    Sinusoid,
    motion_from_spec,
)

ALL = [
    Fixed(0.002),
    Sinusoid(5e-3, 0.37),
    Cardiac(),
    RespirationHeartbeat(),
    FrequencyStep(0.3, 0.6, 10.0, 4e-3),
    HeartRateVariability(4e-3, 1.1),
    Ramp(-1e-3, 4e-3, 2.0, t0=1.0),
]


def upward_crossings(t, x):
    """Times where x crosses its mean upward (linear interpolation)."""
    y = x - x.mean()
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def test_sinusoid_is_the_analytic_sine():
    m = Sinusoid(5e-3, 0.37, phase=0.4, offset=1e-3)
    t = np.linspace(0.0, 20.0, 2001)
    np.testing.assert_allclose(m.position(t), 1e-3 + 5e-3 * np.sin(2 * np.pi * 0.37 * t + 0.4), atol=1e-12)
    np.testing.assert_allclose(m.velocity(t), 5e-3 * 2 * np.pi * 0.37 * np.cos(2 * np.pi * 0.37 * t + 0.4),
                               atol=1e-12)
    assert np.all(m.frequency(t) == 0.37)


@pytest.mark.parametrize("motion", [m for m in ALL if hasattr(m, "amplitude") or isinstance(m, RespirationHeartbeat)],
                         ids=lambda m: type(m).__name__)
def test_amplitude_is_half_the_peak_to_peak_excursion(motion):
    t = np.linspace(0.0, 120.0, 240001)
    x = motion.position(t)
    if isinstance(motion, RespirationHeartbeat):  # two components: bounded by their sum
        assert np.ptp(x) <= 2 * (5e-3 + 2.5e-3) + 1e-9
        assert np.ptp(x) > 2 * 5e-3
    else:
        assert np.ptp(x) == pytest.approx(2 * motion.amplitude, rel=2e-3)


@pytest.mark.parametrize("motion", ALL, ids=lambda m: type(m).__name__)
def test_velocity_is_the_derivative_of_position(motion):
    t = np.linspace(0.5, 9.5, 9001)
    h = 1e-5
    numeric = (motion.position(t + h) - motion.position(t - h)) / (2 * h)
    keep = np.ones_like(t, bool)
    if isinstance(motion, FrequencyStep):
        keep = np.abs(t - motion.rate.t_step) > 2 * h
    if isinstance(motion, Ramp):
        keep = (np.abs(t - motion.t0) > 2 * h) & (np.abs(t - motion.t0 - motion.duration) > 2 * h)
    scale = max(np.abs(numeric).max(), 1e-9)
    assert np.abs(motion.velocity(t) - numeric)[keep].max() < 1e-5 * scale + 1e-12


@pytest.mark.parametrize("motion", ALL, ids=lambda m: type(m).__name__)
def test_scalar_in_float_out_and_arrays_keep_their_shape(motion):
    assert isinstance(motion.position(0.3), float)
    assert isinstance(motion.velocity(0.3), float)
    assert isinstance(motion.frequency(0.3), float)
    t = np.linspace(0, 1, 12).reshape(3, 4)
    for f in (motion.position, motion.velocity, motion.frequency):
        out = f(t)
        assert out.shape == (3, 4)
        assert out[1, 2] == pytest.approx(f(float(t[1, 2])))


def test_fixed_wall_does_not_move():
    m = Fixed(0.002)
    t = np.linspace(0, 10, 11)
    assert np.all(m.position(t) == 0.002) and np.all(m.velocity(t) == 0) and np.all(m.frequency(t) == 0)


def test_cardiac_trace_is_periodic_with_a_fast_systole_and_harmonics():
    m = Cardiac(amplitude=4e-3, freq_hz=1.25)
    period = 1 / 1.25
    t = np.arange(0, 64 * period, period / 400)
    x = m.position(t)
    np.testing.assert_allclose(m.position(t + 3 * period), x, atol=1e-12)
    # the beat is a ventricle-like cycle, not a sine: sharp systolic peak at a third of the cycle
    cycle = x[:400]
    peak = np.argmax(cycle) / 400
    assert peak == pytest.approx(0.33, abs=0.05)
    assert np.argmin(cycle) / 400 < 0.1 or np.argmin(cycle) / 400 > 0.85   # lowest around end-diastole
    rise = np.mean(np.diff(cycle) > 0)
    assert rise < 0.45                                                     # rises faster than it falls
    # spectrum: fundamental at the beat rate, a strong 2nd harmonic and weaker higher ones
    spec = np.abs(np.fft.rfft(x - x.mean()))
    f = np.fft.rfftfreq(len(x), t[1] - t[0])
    k1 = np.argmax(spec)
    assert f[k1] == pytest.approx(1.25, abs=0.02)
    harmonic = [spec[np.argmin(np.abs(f - k * 1.25))] / spec[k1] for k in range(2, 6)]
    assert harmonic[0] > 0.2
    assert min(harmonic) > 0.01
    # follows the keypoint description of the cycle (8 harmonics: close, not exact)
    kp = np.array(CARDIAC_KEYPOINTS)
    lo, hi = cycle.min(), cycle.max()
    keyed = np.interp(kp[:, 0] * period, t[:401], np.r_[cycle, cycle[0]])
    relative = (keyed - lo) / (hi - lo)
    assert np.abs(relative - kp[:, 1]).max() < 0.12


def test_ramp_moves_at_constant_speed_then_stays():
    m = Ramp(-1e-3, 4e-3, 2.0, t0=1.0)
    assert m.position(0.5) == -1e-3 and m.position(2.0) == pytest.approx(1.5e-3) and m.position(9.0) == 4e-3
    assert m.velocity(2.0) == pytest.approx(2.5e-3) and m.velocity(0.5) == 0.0 and m.velocity(3.5) == 0.0
    assert m.frequency(2.0) == 0.0


def test_frequency_step_changes_rate_without_a_jump_in_position():
    m = FrequencyStep(0.3, 0.6, 20.0, 5e-3)
    t = np.arange(0.0, 40.0, 1e-3)
    x = m.position(t)
    ups = upward_crossings(t, x)
    before = np.diff(ups[ups < 20.0])
    after = np.diff(ups[ups > 21.0])
    assert 1 / before.mean() == pytest.approx(0.3, rel=1e-3)
    assert 1 / after.mean() == pytest.approx(0.6, rel=1e-3)
    assert m.frequency(19.999) == 0.3 and m.frequency(20.0) == 0.6
    assert abs(m.position(20.0 + 1e-9) - m.position(20.0 - 1e-9)) < 1e-9
    assert np.abs(np.diff(x)).max() < 2 * np.pi * 0.6 * 5e-3 * 1e-3 * 1.01   # no step in position


def test_heart_rate_variability_rate_wanders_and_beats_follow_the_integral_of_rate():
    m = HeartRateVariability(4e-3, 1.1, seed=3, waveform="sine")
    t = np.arange(0.0, 120.0, 2e-3)
    f = m.frequency(t)
    assert f.mean() == pytest.approx(1.1, abs=0.01)
    assert f.max() - f.min() > 0.1                       # rate varies by > 6 beats/min
    assert f.min() > 1.1 - 0.06 - 0.04 - 1e-9 and f.max() < 1.1 + 0.1 + 1e-9
    ups = upward_crossings(t, m.position(t))
    beats_counted = len(ups)
    beats_from_rate = np.trapezoid(f, t)
    assert abs(beats_counted - beats_from_rate) <= 1.0
    # beat-to-beat intervals follow the instantaneous rate
    mid = 0.5 * (ups[1:] + ups[:-1])
    np.testing.assert_allclose(1 / np.diff(ups), m.frequency(mid), rtol=0.01)
    # a different seed is a different rhythm
    other = HeartRateVariability(4e-3, 1.1, seed=4, waveform="sine")
    assert np.abs(other.frequency(t) - f).max() > 0.01


def test_respiration_plus_heartbeat_shows_both_rates_and_rsa():
    m = RespirationHeartbeat(heart_amplitude=2e-3, heart_hz=1.2, resp_amplitude=5e-3, resp_hz=0.25)
    t = np.arange(0.0, 80.0, 5e-3)
    x = m.position(t)
    spec = np.abs(np.fft.rfft(x - x.mean()))
    freqs = np.fft.rfftfreq(len(x), 5e-3)
    low = freqs < 0.6
    assert freqs[low][np.argmax(spec[low])] == pytest.approx(0.25, abs=0.02)
    band = (freqs > 0.9) & (freqs < 1.5)
    assert freqs[band][np.argmax(spec[band])] == pytest.approx(1.2, abs=0.06)
    hf = m.frequency(t)
    assert hf.mean() == pytest.approx(1.2, abs=0.01) and np.ptp(hf) == pytest.approx(0.1, abs=0.005)
    assert np.all(m.respiration_frequency(t) == 0.25)
    # rate highest while breathing in (RSA): correlate the heart rate with the breath's velocity
    breath_velocity = m.breath.velocity(t)
    assert np.corrcoef(hf, breath_velocity)[0, 1] > 0.5


@pytest.mark.parametrize("motion", ALL, ids=lambda m: type(m).__name__)
def test_specs_round_trip(motion):
    again = motion_from_spec(motion.to_spec())
    t = np.linspace(0, 30, 301)
    np.testing.assert_array_equal(again.position(t), motion.position(t))
    np.testing.assert_array_equal(again.frequency(t), motion.frequency(t))
    assert motion.to_spec()["kind"] in MOTIONS


@pytest.mark.parametrize("build, match", [
    (lambda: Sinusoid(-1e-3, 0.3), "amplitude"),
    (lambda: Sinusoid(1e-3, 0.0), "freq_hz"),
    (lambda: Sinusoid(1e-3, float("nan")), "freq_hz"),
    (lambda: Sinusoid(1e-3, 50.0), "freq_hz"),
    (lambda: Sinusoid(0.2, 0.3), "amplitude"),
    (lambda: Cardiac(n_harmonics=0), "n_harmonics"),
    (lambda: FrequencyStep(0.3, -0.6, 10.0, 1e-3), "f1"),
    (lambda: FrequencyStep(0.3, 0.6, -1.0, 1e-3), "t_step"),
    (lambda: FrequencyStep(0.3, 0.6, 1.0, 1e-3, waveform="square"), "waveform"),
    (lambda: HeartRateVariability(1e-3, 0.1, rsa_depth_hz=0.06, lf_depth_hz=0.04), "depths"),
    (lambda: HeartRateVariability(1e-3, 1.0, seed=1.5), "seed"),
    (lambda: RespirationHeartbeat(resp_hz=1.5, heart_hz=1.0), "resp_hz"),
    (lambda: Fixed(float("inf")), "offset"),
    (lambda: Ramp(0.0, 1e-3, 0.0), "duration"),
    (lambda: motion_from_spec({"kind": "square"}), "unknown motion kind"),
    (lambda: motion_from_spec({"kind": "sinusoid", "amplitude": 1e-3}), "freq_hz"),
    (lambda: motion_from_spec({"kind": "sinusoid", "amplitude": 1e-3, "freq_hz": 1, "colour": 2}), "colour"),
    (lambda: motion_from_spec([1, 2]), "kind"),
])
def test_bad_parameters_are_value_errors_naming_them(build, match):
    with pytest.raises(ValueError, match=match):
        build()

"""Repetitive force correction indexed by the estimated cardiac phase: adaptive feed-forward
cancellation of the periodic force error, harmonic by harmonic.

The tissue motion's model-based feed-forward (``compensation``) leaves a periodic force error:
the waveform's higher harmonics, the static map's and the residual lag's mismatch, the
actuator's own distortion. This module learns a free-angle correction that is periodic in the
tissue phase θ (rad, from ``TissueMotionEstimator``) and cancels that error:

    u(θ) = Re Σ_k C_k e^{ikθ},   k = 1..K                          (the correction, rad)
    C_k ← (1 − λ·Δt) C_k + γ·Δt·e·e^{−i(kθ_f − ψ_k)} / |G_r(k·f)|     (LMS with phase advance)

with e = F_ref − F the force error (N) observed at the phase θ_f of the instant it refers to
(the camera frame's time for a sensorless estimate), ψ_k = 2π·k·f·τ_d(k·f) the phase lag of
the handle→tip response at the k-th harmonic (so each update acts where the command reaches
the force) and |G_r| its amplitude ratio, γ the adaptation gain, λ a leak that forgets what the loop no longer needs. This
is the adaptive feed-forward cancellation of Bodson, Sacks and Khosla (1994), the
harmonic-domain form of repetitive control: stable while the assumed lag ψ_k is within 90° of
the true one, which the identified τ_d(f) gives for the harmonics below ``max_harmonic_hz``.

Harmonics above ``max_harmonic_hz`` are left out (beyond what the actuator follows, and
where τ_d is extrapolated); updates pause while the safety envelope clamps the command (the
error there is the actuator's limit, not the correction's).
"""
from __future__ import annotations

import cmath
import math
from collections.abc import Callable

import numpy as np

TWO_PI = 2.0 * math.pi


class PhaseCorrection:
    """Periodic free-angle correction u(θ) (rad) learned from the force error."""

    def __init__(self, harmonics: int, gain: float, leak: float, max_harmonic_hz: float,
                 max_amplitude: float) -> None:
        if harmonics < 1:
            raise ValueError("harmonics: expected at least 1")
        for name, v in (("gain", gain), ("leak", leak), ("max_harmonic_hz", max_harmonic_hz),
                        ("max_amplitude", max_amplitude)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a finite number ≥ 0, got {v!r}")
        self.K = int(harmonics)
        self.gain = float(gain)
        """γ, rad/(N·s)."""
        self.leak = float(leak)
        """λ, 1/s."""
        self.max_harmonic_hz = float(max_harmonic_hz)
        self.max_amplitude = float(max_amplitude)
        """Bound on Σ|C_k|, rad (the correction never swings the free angle further)."""
        self.C = np.zeros(self.K, dtype=complex)
        self._t: float | None = None

    def reset(self) -> None:
        self.C[:] = 0.0
        self._t = None

    def active(self, freq_hz: float) -> int:
        """Harmonics in use at tissue frequency ``freq_hz``."""
        if not (math.isfinite(freq_hz) and freq_hz > 0):
            return 0
        return min(self.K, int(self.max_harmonic_hz / freq_hz))

    def value(self, theta: float, freq_hz: float) -> float:
        """u(θ), rad."""
        n = self.active(freq_hz)
        if n == 0:
            return 0.0
        k = np.arange(1, n + 1)
        return float(np.real(np.sum(self.C[:n] * np.exp(1j * k * theta))))

    def update(self, t: float, error: float, theta: float, freq_hz: float,
               delay: Callable[[float], float], scale: float = 1.0,
               gain: Callable[[float], float] | None = None) -> None:
        """One LMS step with the force error ``error`` (N) observed at time ``t`` (s) and tissue
        phase ``theta`` (rad); ``delay(f)`` gives τ_d (s) at frequency f, ``gain(f)`` the
        response's amplitude ratio there (each harmonic's step is divided by it, floored at
        0.2, so the harmonics the lag attenuates learn as fast as the others); ``scale`` (0..1)
        shrinks the step (e.g. while the feed-forward is scaled down)."""
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), 0.2)
        self._t = t
        n = self.active(freq_hz)
        if dt <= 0.0 or n == 0 or not math.isfinite(error) or not math.isfinite(theta):
            return
        # harmonics beyond the band right now keep what they learnt (the heart rate's own
        # variability moves k·f back and forth across max_harmonic_hz): frozen, not zeroed
        self.C[:n] *= max(0.0, 1.0 - self.leak * dt)
        for i in range(n):
            k = i + 1
            fk = k * freq_hz
            psi = TWO_PI * fk * float(delay(fk))  # lag of the k-th harmonic through the handle
            norm = 1.0 / max(float(gain(fk)), 0.2) if gain is not None else 1.0
            self.C[i] += self.gain * norm * scale * dt * error * cmath.exp(-1j * (k * theta - psi))
        total = float(np.sum(np.abs(self.C)))
        if total > self.max_amplitude > 0:
            self.C *= self.max_amplitude / total

    def peak_rate(self, freq_hz: float) -> float:
        """Bound on |du/dt| (rad/s) at tissue frequency ``freq_hz``: Σ k·2πf·|C_k| over the active harmonics."""
        n = self.active(freq_hz)
        return float(sum((i + 1) * TWO_PI * freq_hz * abs(self.C[i]) for i in range(n)))

    def pause(self, t: float) -> None:
        """Skip the time since the last update (no learning across it)."""
        self._t = t

    @property
    def amplitudes(self) -> list[float]:
        """|C_k|, rad."""
        return [float(abs(c)) for c in self.C]

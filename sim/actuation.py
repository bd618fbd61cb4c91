"""Actuation chain: linear stage on the handle knob → pull wire → intrinsic curvature.

Stage (:func:`stage_step`): tracks its target at no more than the commanded speed (capped
by the stage's limit) and the acceleration limit, braking so that it stops on the target.

Pull wire (:class:`WireChain`), in order:

1. *Wire lag and creep* — the wire and the polymer shaft are viscoelastic: the effective
   wire pull ``w`` follows the knob displacement ``d`` through a first-order lag (``lag_s``),
   and a fraction ``creep_frac`` of it only through a slow relaxation (``creep_s``):
   ``y' = (d − y)/lag_s``, ``z' = (y − z)/creep_s``, ``w = (1 − β) y + β z``. Statically w = d.
2. *Distributed friction/backlash* — the wire slides in its lumen against friction that
   accumulates along the bending section, so each joint j of the rod sees the wire through a
   play (backlash) operator of half-width ``b_j`` growing linearly from ``play_base_mm`` at
   the base to ``play_tip_mm`` at the distal end: ``u_j ← clip(u_j, w − b_j, w + b_j)``.
   This is rate independent: pushing and pulling give different tip angles for the same d
   (static hysteresis, thesis Fig. 6.6) and, because the distal joints lag more, different
   shapes for the same tip angle (the position loop of width LW, Table 6.1).
3. *Shaft shortening* — the wire tension compresses the shaft, so the body retracts into the
   sheath by ``shortening``·w; friction of the body in the sheath makes that retraction follow
   through a play of half-width ``sheath_play_mm``. The result, ``slip0`` (m, ≤ 0), is the rest
   position of the rod's base slip spring. It shifts the tip path along the sheath axis
   between pushing and pulling: the tip position loop (width LW, Table 6.1), rate independent.
4. *Viscoelastic bending* — the polymer section's bending trails its wire drive through a
   first-order lag (``tip_lag_s``): per joint, ``ξ_j' = (u_j − ξ_j)/tip_lag_s``.
5. *Capstan friction on the curvature distribution* — the wire rubs on its curved lumen, so
   its tension falls off along the section while it is being pulled and grows while it is
   released (capstan law, coefficient ``wire_friction``): joint j's share of the bending is
   scaled by exp(−μ σ θ_j), θ_j the bend from the base to j, σ ∈ [−1, 1] the friction state,
   which reverses over ``friction_transition_mm`` of wire travel (a Dahl-like transition).
   The total (the free tip angle) is kept, only its distribution changes: pulling bends the
   proximal part more, releasing the distal part, so the tip takes a different path out and
   back — the position loop of Table 6.1 (LW), rate independent, as is the angle map.
6. *Viscous drag on the curvature distribution* — the wire slides through its lubricated
   lumen against a drag proportional to its sliding speed (rate dependent, unlike 5). The
   wire is anchored at the distal end, so at arc length s it slides at r·Φ̇·(1 − C(s)), with
   r its offset from the neutral axis, Φ̇ the rate of the free tip angle and C(s) the share of
   the bend proximal of s; integrating the drag from the base, the tension falls by
   c·r·Φ̇·G(s), G(s) = ∫₀ˢ (1 − C) ds′, while the wire shortening r·Φ still fixes the total
   bend. Joint j's rest angle therefore moves by ``Δα_j = −wire_drag_s · Φ̇ · w_j (g_j − ḡ)``
   (g = G/L, ḡ its weight-average; the total is unchanged): pulling fast bends the proximal
   part more, releasing fast the distal part. ``wire_drag_s`` = c·r²·P₀·L/EI (s), P₀ the
   integrated curvature profile. The wire cannot push, so no joint's rest angle goes below
   0 (clipped and the total restored). This keeps the position loop open when the travel
   shrinks at high actuation frequency, where the rate-independent loops of 2-5 close
   (Table 6.1: LW ≈ 4 mm at every frequency).
7. *Curvature map* — wire drive → curvature with the power-law shape of eq 3.12 (little
   bending for small pulls, steep beyond; the first ``slack_mm`` of drive only takes up the
   wire's slack): a joint whose drive is u would, if every joint had it, give the free tip
   angle ``map_gain_deg·((max(u_mm − slack_mm, 0) + 1)^map_exponent − 1)``; that angle is
   spread over the joints by the curvature profile (ch. 5: ~0 at the base, rising over the
   first 2 cm, constant 2-6 cm, ~0 on the rigid tip).

Effects the slave does not model, each off in the default bench (their keys in
:class:`sim.config.ActuationConfig`):

* *Smooth wire hysteresis* (``wire_hysteresis_mm``, ``wire_hysteresis_travel_mm``): a
  Dahl-type friction of the wire in its lumen between 1 and 2. The drive the plays of 2 see is
  w − h, with h saturating toward ±H in the direction of travel over a travel scale δ:
  ``h ← σH + (h − σH)·exp(−|Δw|/δ)``, σ = sign(Δw). Its branches are exponential in the
  travel since the last reversal, not power laws of the knob displacement like eq 3.12's.
* *Stick-slip of the body in the sheath* (``sheath_static_ratio`` r, ``sheath_elements`` K):
  the retraction of 3 is the mean of K contacts along the sheath, contact i with kinetic
  half-width b_i (spread evenly over 0.5-1.5 × ``sheath_play_mm``): it sticks until the
  shortening target is r·b_i away, then slips to b_i from it, a jump of (r − 1)·b_i.
* *Wear* (``wear_slack_mm_per_m``, ``wear_age_m``; thesis Fig. 6.19: after repeated use the
  tip bends to less than 60° instead of more than 90°): the wire's dead band of 7 grows with the
  wire travel accumulated, ``slack_mm + wear_slack_mm_per_m·(wear_age_m + Σ|Δw|)``, so the
  handle map drifts over a session.

All functions broadcast over leading batch axes (used to run several sweeps at once).
"""
from __future__ import annotations

import math

import numpy as np

from sim.config import ActuationConfig, CatheterConfig


def stage_step(pos: np.ndarray, vel: np.ndarray, target: np.ndarray, vmax: np.ndarray,
               amax: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the stage (m, m/s): accelerate toward ``target`` within ``vmax``/``amax``
    and brake so as to stop on it. Semi-implicit Euler (x += v_new·dt); the braking speed is
    the discrete one, the largest v from which steps of decreasing speed v, v − a·dt, …
    cover no more than the remaining distance. Returns the new (position, velocity)."""
    err = target - pos
    adt = amax * dt
    v_stop = adt * (np.sqrt(0.25 + 2.0 * np.abs(err) / (adt * dt)) - 0.5)
    v_des = np.sign(err) * np.minimum(vmax, v_stop)
    v_new = vel + np.clip(v_des - vel, -adt, adt)
    step = v_new * dt
    arrive = (np.abs(step) >= np.abs(err)) & (np.abs(v_new) <= adt * (1 + 1e-9))
    pos_new = np.where(arrive, target, pos + step)
    return pos_new, np.where(arrive, 0.0, v_new)


def stage_step_scalar(pos: float, vel: float, target: float, vmax: float, amax: float,
                      dt: float) -> tuple[float, float]:
    """:func:`stage_step` for one stage in plain floats (the World's 1 ms loop); same law."""
    err = target - pos
    adt = amax * dt
    v_stop = adt * (math.sqrt(0.25 + 2.0 * abs(err) / (adt * dt)) - 0.5)
    v_des = math.copysign(min(vmax, v_stop), err) if err != 0.0 else 0.0
    v_new = vel + min(max(v_des - vel, -adt), adt)
    step = v_new * dt
    if abs(step) >= abs(err) and abs(v_new) <= adt * (1 + 1e-9):
        return target, 0.0
    return pos + step, v_new


def curvature_profile(s: np.ndarray, cath: CatheterConfig) -> np.ndarray:
    """Shape of the pull-wire curvature along the flexing section (0..1), ch. 5."""
    s = np.asarray(s, dtype=float)
    rise = np.clip(s / cath.ramp_length, 0.0, 1.0)
    fall = np.clip((cath.flex_length - s) / max(cath.flex_length - cath.plateau_end, 1e-12), 0.0, 1.0)
    return np.minimum(rise, fall)


def joint_weights(s_joint: np.ndarray, cell: np.ndarray, cath: CatheterConfig, samples: int = 16) -> np.ndarray:
    """∫ profile over each joint's dual cell, normalised to sum to 1."""
    w = np.empty(len(s_joint))
    for j, (s, c) in enumerate(zip(s_joint, cell)):
        lo = max(s - 0.5 * c, 0.0) if 0 < j < len(s_joint) - 1 else (s if j == 0 else s - c)
        hi = lo + c
        x = lo + (np.arange(samples) + 0.5) / samples * c
        w[j] = np.mean(curvature_profile(x, cath)) * (hi - lo)
    return w / np.sum(w)


def free_angle_deg(u: np.ndarray, act: ActuationConfig, extra_slack_mm: np.ndarray | float = 0.0) -> np.ndarray:
    """Free-space tip angle (deg) if every joint's wire drive were ``u`` (m): eq 3.12's form
    Φ = a (d + 1)^b + c, with the wire's slack taken up first and Φ(0) = 0.
    ``extra_slack_mm``: dead band added by wear, mm (broadcasts against ``u``)."""
    u_mm = np.maximum(np.asarray(u, dtype=float) * 1e3 - act.slack_mm - extra_slack_mm, 0.0)
    return act.map_gain_deg * ((u_mm + 1.0) ** act.map_exponent - 1.0)


def _drag_shape(s_joint: np.ndarray, weights: np.ndarray, length: float) -> np.ndarray:
    """w_j (g_j − ḡ): g = G/L with G(s) = ∫₀ˢ (1 − C) ds′, C the cumulative bend share of
    the rest profile (see the module docstring, step 6)."""
    c = np.cumsum(weights) - 0.5 * weights                  # bend share proximal of each joint
    g = np.concatenate([[0.0], np.cumsum(0.5 * ((1 - c[1:]) + (1 - c[:-1])) * np.diff(s_joint))]) / length
    return weights * (g - np.sum(weights * g))


class WireChain:
    """State of the pull-wire chain for one catheter (or a batch: ``shape`` leading axes)."""

    def __init__(self, act: ActuationConfig, s_joint: np.ndarray, weights: np.ndarray,
                 length: float, shape: tuple[int, ...] = (), d0: float | np.ndarray = 0.0) -> None:
        self.act = act
        frac = np.asarray(s_joint, dtype=float) / length
        self.half_play = 1e-3 * (act.play_base_mm + (act.play_tip_mm - act.play_base_mm) * frac)
        """Play half-width per joint, m."""
        self.weights = np.asarray(weights, dtype=float)
        d0 = np.broadcast_to(np.asarray(d0, dtype=float), shape)
        self.y = np.array(d0, dtype=float)
        self.z = np.array(d0, dtype=float)
        big_h, delta = 1e-3 * act.wire_hysteresis_mm, 1e-3 * act.wire_hysteresis_travel_mm
        self.hyst = big_h * -np.expm1(-d0 / delta)
        """State h of the smooth wire hysteresis (m), settled after a slow push from 0 to d0."""
        # settled after a slow push to d0 (the wire drive trails the knob by the play)
        self.u = np.maximum((d0 - self.hyst)[..., None] - self.half_play, 0.0) * np.ones_like(self.half_play)
        self.sheath_play = 1e-3 * act.sheath_play_mm
        self._stick_slip = act.sheath_static_ratio != 1.0 or act.sheath_elements != 1
        k = act.sheath_elements
        self.sheath_widths = self.sheath_play * (0.5 + np.arange(k) / (k - 1)) if k > 1 else np.full(1, self.sheath_play)
        """Kinetic half-width of each contact of the body along the sheath, m."""
        self.sheath_x = np.minimum(0.0, -act.shortening * d0[..., None] + self.sheath_widths)
        """Retraction held by each contact (m; used with stick-slip)."""
        self.slip0 = np.mean(self.sheath_x, axis=-1) if self._stick_slip else \
            np.minimum(0.0, -act.shortening * d0 + self.sheath_play)
        """Rest position of the base slip (m): retraction into the sheath is negative."""
        self.travel = np.zeros(shape)
        """Wire travel accumulated in this session, m (wears the actuation)."""
        self.xi = self.u.copy()
        """Lagged wire drive per joint that sets the curvature, m."""
        self.sigma = np.ones(shape)
        """Friction state of the wire in its lumen: +1 pulling, −1 releasing."""
        self.phi = self.free_tip_angle()
        """Free tip angle of the current drive, rad."""
        self.phi_rate = np.zeros(shape)
        """Its rate Φ̇ over the last step, rad/s (sets the wire's sliding speed, the drag)."""
        self.drag_shape = _drag_shape(np.asarray(s_joint, dtype=float), self.weights, length)
        """w_j (g_j − ḡ) per joint: the viscous drag's redistribution of the bend per unit of
        ``wire_drag_s``·Φ̇ (sums to 0)."""

    @property
    def wear_slack_mm(self) -> np.ndarray | float:
        """Dead band added by wear so far, mm."""
        a = self.act
        return a.wear_slack_mm_per_m * (a.wear_age_m + self.travel) if a.wear_slack_mm_per_m else 0.0

    @property
    def wire(self) -> np.ndarray:
        """Effective wire pull w (m) after lag and creep."""
        b = self.act.creep_frac
        return (1.0 - b) * self.y + b * self.z

    def step(self, d: np.ndarray | float, dt: float) -> None:
        """Advance by ``dt`` (s) with knob displacement ``d`` (m), exact for d held over dt."""
        d = np.asarray(d, dtype=float)
        a1 = -np.expm1(-dt / self.act.lag_s)
        a2 = -np.expm1(-dt / self.act.creep_s)
        w_old = self.wire
        self.z = self.z + (self.y - self.z) * a2
        self.y = self.y + (d - self.y) * a1
        w = self.wire[..., None]
        self.sigma = np.clip(self.sigma + (w[..., 0] - w_old) / (1e-3 * self.act.friction_transition_mm), -1.0, 1.0)
        drive = w
        if self.act.wire_hysteresis_mm:
            dw = w[..., 0] - w_old
            big_h = 1e-3 * self.act.wire_hysteresis_mm * np.sign(dw)
            self.hyst = big_h + (self.hyst - big_h) * np.exp(-np.abs(dw) / (1e-3 * self.act.wire_hysteresis_travel_mm))
            drive = w - self.hyst[..., None]
        if self.act.wear_slack_mm_per_m:
            self.travel = self.travel + np.abs(w[..., 0] - w_old)
        self.u = np.clip(self.u, drive - self.half_play, drive + self.half_play)
        self.xi = self.xi + (self.u - self.xi) * (-np.expm1(-dt / self.act.tip_lag_s))
        target = -self.act.shortening * w[..., 0]
        if self._stick_slip:
            self.slip0 = self._sheath_step(target)
        else:
            self.slip0 = np.clip(self.slip0, target - self.sheath_play, target + self.sheath_play)
        phi = self.free_tip_angle()
        self.phi_rate = (phi - self.phi) / dt
        self.phi = phi

    def _sheath_step(self, target: np.ndarray) -> np.ndarray:
        """Stick-slip of the contacts along the sheath toward the shortening ``target`` (m):
        a contact r·b_i or more from it slips to b_i from it; returns their mean retraction."""
        t = target[..., None]
        b = self.sheath_widths
        static = self.act.sheath_static_ratio * b
        x = self.sheath_x
        x = np.where(x - t >= static, t + b, x)
        x = np.where(t - x >= static, t - b, x)
        self.sheath_x = x
        return np.mean(x, axis=-1)

    def _angles_deg(self) -> np.ndarray:
        slack = self.wear_slack_mm
        return free_angle_deg(self.xi, self.act, slack[..., None] if np.ndim(slack) else slack)

    def alpha(self) -> np.ndarray:
        """Joint rest angles (rad), shape (…, joints)."""
        base = np.deg2rad(self._angles_deg()) * self.weights
        mu, drag = self.act.wire_friction, self.act.wire_drag_s
        if mu == 0.0 and drag == 0.0:
            return base
        total = np.sum(base, axis=-1)
        alpha = base
        if mu != 0.0:
            theta = np.cumsum(base, axis=-1) - 0.5 * base        # bend from the base to each joint
            alpha = base * np.exp(-mu * self.sigma[..., None] * theta)
        if drag != 0.0:
            alpha = np.maximum(alpha - drag * self.phi_rate[..., None] * self.drag_shape, 0.0)
        new = np.sum(alpha, axis=-1)
        return alpha * (total / np.where(new > 0, new, 1.0))[..., None]

    def free_tip_angle(self) -> np.ndarray:
        """Tip angle in free space for the current drive (rad); the friction redistribution
        leaves it unchanged."""
        return np.sum(np.deg2rad(self._angles_deg()) * self.weights, axis=-1)


__all__ = ["stage_step", "stage_step_scalar", "curvature_profile", "joint_weights", "free_angle_deg", "WireChain"]

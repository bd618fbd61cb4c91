"""Which measurement of the tissue's position feeds the tissue-motion filter, frame by frame.

* ``camera`` — the tissue's blue disc seen in the frame, along the tissue's motion axis;
* ``tip`` — not seen, but the tip is in contact: a tip pressed on the tissue with a held force
  keeps its indentation, so it moves with the tissue. Its position along the motion axis, plus
  the offset between the two measured while both were available, stands in for the tissue's
  (the offset keeps the filter's mean from jumping when the source changes);
* none — neither (tissue not visible and no contact): the filter gets no measurement and the
  slave says so (``reason``).

The motion axis is the contact normal the operator gives (``estimation.contact_direction``
points from the tissue toward the tip; the tissue position grows toward the catheter).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from shared.devices import TipObservation

CAMERA = "camera"
TIP = "tip"


@dataclass(frozen=True)
class TissueSample:
    """One measurement for the filter, or why there is none."""

    position: float | None
    """Tissue position along its motion axis, m (None: no measurement from this frame)."""
    source: str | None
    """``camera``, ``tip`` or None."""
    reason: str | None
    """Why there is no measurement (None when there is one)."""
    stamp: float | None = None
    """Exposure time of the frame, s."""
    indentation: float | None = None
    """Tissue position less the tip's along the motion axis (m) when the frame shows both and
    the tip is in contact: the tip's indentation of the tissue up to a constant. Its ripple
    follows the contact force's (a constant force keeps a constant indentation) with no force
    model in between, so it shows the true force ripple whatever the force estimate's error."""


class TissueSource:
    """Picks the tissue measurement of each frame; see the module docstring.

    ``axis``: the contact normal's direction, rad. ``offset_tau_s``: time constant (s) of the
    running mean of (disc − tip) along the axis while both are seen in contact."""

    def __init__(self, axis: float, offset_tau_s: float = 2.0) -> None:
        if not math.isfinite(axis):
            raise ValueError(f"axis must be finite, got {axis!r}")
        if not (math.isfinite(offset_tau_s) and offset_tau_s > 0):
            raise ValueError(f"offset_tau_s must be finite and > 0, got {offset_tau_s!r}")
        self.ux, self.uy = math.cos(axis), math.sin(axis)
        self.offset_tau_s = float(offset_tau_s)
        self.offset: float | None = None
        """Mean of (disc − tip) along the axis in contact, m (None until both were seen)."""
        self._camera_seen = False
        self._last_offset_stamp: float | None = None

    def _tip_along(self, obs: TipObservation) -> float:
        return obs.tip[0] * self.ux + obs.tip[1] * self.uy

    def sample(self, obs: TipObservation, contact: bool) -> TissueSample:
        """The measurement of frame ``obs`` (``contact``: the slave's contact flag now)."""
        tissue = obs.tissue
        if tissue is not None and math.isfinite(tissue):
            self._camera_seen = True
            indentation = None
            if contact:
                indentation = float(tissue - self._tip_along(obs))
                self._learn_offset(indentation, obs.stamp)
            return TissueSample(float(tissue), CAMERA, None, obs.stamp, indentation)
        seen = obs.tissue_reason or "no tissue position in the frame"
        if not contact:
            return TissueSample(None, None, f"{seen}; tip not in contact", obs.stamp)
        if self._camera_seen and self.offset is None:
            return TissueSample(None, None, f"{seen}; tip-to-tissue offset not yet measured", obs.stamp)
        return TissueSample(self._tip_along(obs) + (self.offset or 0.0), TIP, None, obs.stamp)

    def _learn_offset(self, value: float, stamp: float) -> None:
        if self.offset is None or self._last_offset_stamp is None:
            self.offset = value
        else:
            dt = max(stamp - self._last_offset_stamp, 0.0)
            self.offset += (1.0 - math.exp(-dt / self.offset_tau_s)) * (value - self.offset)
        self._last_offset_stamp = stamp

"""The slave's camera path on a simulated world (harness: it joins the plant and the slave).

A world that renders (``vision=True``) hands over frames only; the slave turns them into
observations with its own frame path, as on hardware. A world on the fast path offers its
measurement model of that vision directly (``world.tracker``).
"""
from __future__ import annotations

from slave.frame_path import FrameTracker, FrameVisionConfig
from sim.world import World


def frame_vision_config(world: World, tissue_axis: float | None) -> FrameVisionConfig:
    """What a set-up gives the slave's vision: the camera calibration, the catheter's distal
    marker to tip-end distance, and the tissue's motion axis (rad, the contact normal)."""
    cal = world.camera_calibration
    cath = world.cfg.catheter
    return FrameVisionConfig(mm_per_px=cal["mm_per_px"], base_px=tuple(cal["base_px"]),
                             tip_offset=cath.tip_length - cath.marker_offsets[1], tissue_axis=tissue_axis)


def tip_tracker(world: World, tissue_axis: float | None, threaded: bool = False):
    """The slave's ``TipTracker`` on ``world``: its frame path on the rendered camera (in simulated
    time unless ``threaded``), else the world's fast-path model."""
    if world.camera is not None:
        return FrameTracker(world.camera, frame_vision_config(world, tissue_axis), threaded=threaded)
    return world.tracker

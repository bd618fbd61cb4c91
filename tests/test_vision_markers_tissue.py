"""``track_markers`` with tissue in view: simulator frames with the tip pressing a wall, painted
with a mottled pink tissue and a blue disc (``sim.tissue_texture``). The markers must come out
where the renderer drew them, and no tissue blob may ever be taken for one."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.scenarios.setup import default_bench
from sim.tissue_texture import paint_tissue
from sim.world import World, tissue_across_tip_path
from slave.vision import LossReason, track_markers_detailed


@pytest.fixture(scope="module")
def pressed_frames():
    """(frame, truth) with the tip in contact with walls tilted 0-30° across its path."""
    cfg = default_bench()
    out = []
    for k, tilt in enumerate((0.0, 15.0, 30.0)):
        w = World(tissue_across_tip_path(cfg, 0.015, tilt=math.radians(tilt)), seed=k, handle0=0.014)
        w.actuator.command(0.0165, 0.005)
        w.advance(1.5)
        assert w.truth().in_contact
        out.append(w.render(rng=np.random.default_rng(k)))
    return out, cfg.camera.calibration()


@pytest.mark.parametrize("texture", [0.5, 1.0, 1.6])
def test_markers_found_where_drawn_with_pink_tissue_against_the_tip(pressed_frames, texture):
    frames, cam = pressed_frames
    rng = np.random.default_rng(11)
    for img, truth in frames:
        (p0, n) = truth.tissue_px
        painted = paint_tissue(img, p0, n, rng, texture=texture)
        r = track_markers_detailed(painted, cam["mm_per_px"], cam["base_px"])
        assert r.ok, r.reason
        for got, name in ((r.proximal_px, "proximal"), (r.distal_px, "distal")):
            want = truth.markers_px[name]
            assert math.hypot(got[0] - want[0], got[1] - want[1]) < 0.3
        if texture <= 1.0:
            assert len(r.candidates) == 2        # a typical pink adds no candidate at all


def test_tissue_alone_is_never_a_marker(pressed_frames):
    frames, cam = pressed_frames
    img, truth = frames[0]
    blank = np.full_like(img, 208)
    rng = np.random.default_rng(3)
    for texture in (1.0, 2.5):                    # even deep-red flecks
        painted = paint_tissue(blank, (320.0, 240.0), (0.0, 1.0), rng, texture=texture)
        r = track_markers_detailed(painted, cam["mm_per_px"], cam["base_px"])
        assert not r.ok and r.reason in (LossReason.NO_MARKERS, LossReason.OFF_CATHETER)

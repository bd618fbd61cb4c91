"""The slave's tissue tracker on simulator frames (the blue disc on the pink tissue), and the
fast camera path's measurement model checked against what the vision returns from rendered
frames."""
import math

import numpy as np
import pytest

from shared.devices import Frame
from sim.config import load_bench_config, with_overrides
from sim.render import render_frame
from sim.tissue import Sinusoid
from sim.world import World
from slave.frame_path import FrameVisionConfig, observe_frame
from slave.vision.markers import track_markers_detailed
from slave.vision.tissue_marker import TissueLoss, track_tissue, track_tissue_detailed


@pytest.fixture(scope="module")
def cfg():
    return with_overrides(load_bench_config(), {"tissue.point": [0.06955, 0.026]})


def _frames(cfg, n=24, seed=3):
    """Rendered frames of the tip pressing on a moving wall, with the world's truth."""
    w = World(cfg, seed=seed, motion=Sinusoid(amplitude=0.005, freq_hz=0.37), handle0=0.018)
    out = []
    for k in range(1, n + 1):
        w.advance(0.37 * k)
        img, truth = w.render()
        out.append((img, truth, w.tissue_marker()[0], w.markers()))
    return out


def test_disc_centroid_is_sub_pixel_on_rendered_frames(cfg):
    cam = cfg.camera
    errs = []
    for img, truth, centre, _ in _frames(cfg, n=12):
        got = track_tissue(img, cam.mm_per_px, cam.base_px)
        assert got is not None
        errs.append(np.subtract(got["marker_px"], truth.tissue_marker_px))
        assert np.allclose(np.array(got["marker_mm"]) * 1e-3, centre, atol=0.2 * cam.metres_per_px)
    assert np.sqrt(np.mean(np.square(errs))) < 0.1        # px


def test_no_disc_means_no_position_with_a_reason(cfg):
    cam = cfg.camera
    w = World(cfg, seed=0, handle0=0.018)
    cl = w.truth_centerline()
    tissue = w.tissue_surface()
    plain, _ = render_frame(cl, cfg.catheter.tip_length, cfg.catheter.diameter, w.markers(), tissue, cam,
                            np.random.default_rng(0))           # pink tissue, red and green discs, no blue one
    assert track_tissue(plain, cam.mm_per_px, cam.base_px) is None
    assert track_tissue_detailed(plain, cam.mm_per_px, cam.base_px).reason is TissueLoss.NOT_VISIBLE
    right_edge = np.array([(cam.width - 1 - cam.base_px[0]) * cam.metres_per_px, 0.027])
    at_border, _ = render_frame(cl, cfg.catheter.tip_length, cfg.catheter.diameter, w.markers(), tissue, cam,
                                np.random.default_rng(0), tissue_marker=(right_edge, 0.003))
    assert track_tissue_detailed(at_border, cam.mm_per_px, cam.base_px).reason is TissueLoss.AT_BORDER
    k = len(cl) // 2                                              # the catheter passes over half the disc
    d = (cl[k + 1] - cl[k]) / np.linalg.norm(cl[k + 1] - cl[k])
    on_edge = cl[k] + 0.5 * cfg.catheter.diameter * np.array([-d[1], d[0]])
    hidden, _ = render_frame(cl, cfg.catheter.tip_length, cfg.catheter.diameter, w.markers(), None, cam,
                             np.random.default_rng(0), tissue_marker=(on_edge, 0.003))
    assert track_tissue_detailed(hidden, cam.mm_per_px, cam.base_px).reason in (TissueLoss.PARTLY_HIDDEN,
                                                                                TissueLoss.TOO_SMALL)
    with pytest.raises(ValueError, match="mm_per_px"):
        track_tissue(plain, 0.0, cam.base_px)
    with pytest.raises(ValueError, match="image_bgr"):
        track_tissue(plain[..., 0], cam.mm_per_px, cam.base_px)


def test_fast_path_model_is_no_more_optimistic_than_the_vision_on_rendered_frames(cfg):
    """The fast path's pixel noise (σ = camera.marker_noise_px on every centroid) bounds what the
    vision measures on rendered frames, and the vision has no bias the model leaves out."""
    cam = cfg.camera
    marker_err, tissue_err = [], []
    for img, _, centre, markers in _frames(cfg):
        track = track_markers_detailed(img, cam.mm_per_px, cam.base_px)
        assert track.reason is None
        for name, seen in (("proximal", track.proximal_mm), ("distal", track.distal_mm)):
            marker_err.append((np.asarray(seen) * 1e-3 - np.asarray(markers[name])) / cam.metres_per_px)
        got = track_tissue(img, cam.mm_per_px, cam.base_px)
        tissue_err.append((np.asarray(got["marker_mm"]) * 1e-3 - centre) / cam.metres_per_px)
    for err in (np.array(marker_err), np.array(tissue_err)):
        assert np.sqrt(np.mean(err ** 2)) <= cam.marker_noise_px
        assert np.all(np.abs(err.mean(axis=0)) < 0.1)
    # and the model delivers the noise it states, on the tissue position along the normal
    w = World(cfg, seed=4, motion=Sinusoid(amplitude=0.005, freq_hz=0.37), handle0=0.018)
    n = np.array(cfg.tissue.normal)
    rest = float(np.array(cfg.tissue.point) @ n) - cfg.tissue.marker_depth
    model_err = []
    for k in range(1, 301):
        w.advance(k / cam.fps)
        obs = w.tracker.latest()
        if obs is not None and obs.tissue is not None:
            model_err.append((obs.tissue - rest - float(w.motion.position(obs.stamp))) / cam.metres_per_px)
    model_err = np.unique(np.round(model_err, 9))
    assert len(model_err) > 100
    assert np.std(model_err) == pytest.approx(cam.marker_noise_px, rel=0.2)


def test_frame_path_reports_the_tissue_along_the_given_axis(cfg):
    cam = cfg.camera
    img, truth, centre, _ = _frames(cfg, n=1)[0]
    axis = math.atan2(cfg.tissue.normal[1], cfg.tissue.normal[0])
    vis = FrameVisionConfig(cam.mm_per_px, cam.base_px, tip_offset=0.004, tissue_axis=axis)
    res = observe_frame(Frame(img, 1.5, 0), vis)
    assert res.observation is not None and res.observation.stamp == 1.5
    assert res.observation.tissue == pytest.approx(float(centre @ np.array(cfg.tissue.normal)), abs=0.05e-3)
    off = observe_frame(Frame(img, 1.5, 0), FrameVisionConfig(cam.mm_per_px, cam.base_px))
    assert off.observation.tissue is None and off.tissue_reason == "tissue tracking off"

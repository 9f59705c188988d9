"""The extractor-breaking scenes: each loads, renders at low spp, and keeps its promises;
the step-target calibration agrees with the camera model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.pipeline.frames.frame import render_frame
from bench.render import radiance as render
from bench.render import scene, truth


def _valid(table):
    keep = table.state == "valid"
    return table.cols[keep], table.rows[keep], table.height_mm[keep]


def _laser(name: str, spp: int, **overrides) -> tuple[np.ndarray, object]:
    """Noise-free laser radiance (H, W) and the loaded scene."""
    loaded = scene.load(scene.resolve(name), spp=spp, **overrides)
    laser, _, _ = render.render_radiance(loaded)
    return laser, loaded


# ------------------------------------------------------------------------- profile_target_untilted
def test_untilted_is_the_profile_target_without_tilt(variant):
    base = scene.load(scene.resolve("profile_target"), spp=1)
    flat = scene.load(scene.resolve("profile_target_untilted"), spp=1)
    assert flat.camera.tilt_deg == 0.0 and abs(base.camera.tilt_deg) > 1
    assert flat.camera.focus_distance == pytest.approx(base.camera.focus_distance)
    assert flat.camera.f_number == base.camera.f_number
    # Same geometry: the same columns see a valid line.
    a = truth.compute_truth(base.scene, base.camera, base.lasers[0])
    b = truth.compute_truth(flat.scene, flat.camera, flat.lasers[0])
    assert abs(len(set(_valid(a)[0])) - len(set(_valid(b)[0]))) <= 3


def test_untilted_belt_line_is_wider(variant):
    """Defocus widens the belt line (the tilted camera keeps it sharp)."""
    widths = {}
    for name in ("profile_target", "profile_target_untilted"):
        laser, loaded = _laser(name, 16, f_number=1.4)
        cols, rows, h = _valid(truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]))
        belt = (np.abs(h) < 1e-6) & (cols < 200)
        r = np.arange(laser.shape[0], dtype=np.float64)[:, None]
        img = laser[:, cols[belt]] * (np.abs(r - rows[belt]) <= 12)
        mu = (img * r).sum(0) / img.sum(0)
        widths[name] = np.median(np.sqrt((img * (r - mu) ** 2).sum(0) / img.sum(0)))
    assert widths["profile_target_untilted"] > 1.15 * widths["profile_target"]


# ------------------------------------------------------------------------------ calibration_steps
def test_calibration_steps_truth_has_the_known_heights(variant):
    frame = render_frame(scene.resolve("calibration_steps"), spp=2)
    cols, rows, h = _valid(frame.truth)
    for height in (0.0, 5.0, 10.0, 20.0, 30.0, 40.0):
        assert np.sum(np.abs(h - height) < 1e-6) >= 50, height
    # Heights above the belt: only the tread heights (risers in between are few columns).
    on_tread = np.isin(np.round(h, 6), [0, 5, 10, 20, 30, 40])
    assert on_tread.mean() > 0.9


def test_calibrate_scene_agrees_with_the_camera_model(variant, tmp_path):
    from bench.pipeline.jobs.calibrate import calibrate_scene

    result = calibrate_scene("calibration_steps", tmp_path, spp=4)
    saved = json.loads((tmp_path / "calibration_fit.json").read_text())
    assert saved["n_pairs"] == result["n_pairs"] > 300
    assert result["rms_height_mm"] < 0.3
    assert result["model_diff_calibrated_mm"] < 0.1
    assert {t["height_mm"] for t in result["per_tread"]} == {0.0, 5.0, 10.0, 20.0, 30.0, 40.0}
    assert all(t["n"] >= 20 for t in result["per_tread"])
    from bench.model.calibration import Calibration

    fitted = Calibration.load(tmp_path / "calibration.json")
    assert np.allclose(fitted.H, np.asarray(result["H"]))


def test_calibrate_scene_rejects_a_scene_without_a_target(variant, tmp_path):
    from bench.pipeline.jobs.calibrate import CalibrationError, calibrate_scene

    with pytest.raises(CalibrationError, match="CALIBRATION_TARGET"):
        calibrate_scene("profile_target_untilted", tmp_path)


def test_pair_columns_excludes_edges_and_pairs_known_heights(variant):
    from bench.pipeline.jobs.calibrate import pair_columns

    loaded = scene.load(scene.resolve("calibration_steps"), spp=1)
    cols, rows, _ = _valid(truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]))
    line = np.full(loaded.camera.width, np.nan)
    line[cols] = rows  # (a column with two crossings keeps the last: a riser, excluded anyway)
    from bench.pipeline.jobs.calibrate import target_treads

    treads = target_treads(loaded.source)  # the XML scene's treads come from its .py
    pc, pr, px, ph, k = pair_columns(loaded.camera, line, treads)
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    true_h = {int(c): hh for c, hh in zip(*_valid(t)[::2], strict=True)}
    assert np.allclose([true_h[int(c)] for c in pc], ph, atol=1e-6)
    assert np.all(px >= treads[k, 0] + 3.0 - 1e-9) and np.all(px <= treads[k, 1] - 3.0 + 1e-9)


# ----------------------------------------------------------------------------------- ghost_corner
def _second_peak_share(laser: np.ndarray, table) -> float:
    """Share of flank columns with a local radiance maximum >= 30 % of the direct peak more than
    3 px from the true row (3-row smoothing against Monte Carlo noise)."""
    from scipy.ndimage import uniform_filter1d

    cols, rows, _ = _valid(table)
    flank = np.abs(rows - 320.0) > 0.5
    cols, rows = cols[flank], rows[flank]
    sm = uniform_filter1d(laser[:, cols].astype(np.float64), 3, axis=0)
    r = np.arange(sm.shape[0])[:, None]
    is_max = np.zeros_like(sm, dtype=bool)
    is_max[1:-1] = (sm[1:-1] >= sm[:-2]) & (sm[1:-1] >= sm[2:]) & (sm[1:-1] > 0)
    direct = np.where(np.abs(r - rows) <= 2, sm, 0).max(0)
    far = np.where((np.abs(r - rows) > 3) & is_max, sm, 0).max(0)
    return float(np.mean(far >= 0.3 * direct))


def test_ghost_corner_shows_a_second_line_only_with_interreflections(variant):
    laser2, loaded = _laser("ghost_corner", 16)
    table = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    laser1, _ = _laser("ghost_corner", 16, max_depth=1)
    assert loaded.max_depth == 2
    assert _second_peak_share(laser2, table) > 0.2
    assert _second_peak_share(laser1, table) < 0.05


# --------------------------------------------------------------------------------- electrode_burr
def test_electrode_burr_truth_has_the_burr_heights_and_saturates(variant):
    frame = render_frame(scene.resolve("electrode_burr"), spp=4)
    module = scene.load_module(scene.SCENES_DIR / "electrode_burr.py")
    cols, rows, h = _valid(frame.truth)
    x, _ = frame.calibration.to_plane(cols, rows)
    for i, known_um in enumerate(module.BURR_HEIGHTS_UM):
        a, b = module.burr_extent(i)
        top = h[(x >= a) & (x <= b)].max()
        assert (top - module.FOIL_THICKNESS_MM) * 1e3 == pytest.approx(known_um, abs=1.0)
    # ~15.6 µm per column and ~66 px per mm of height at the image centre.
    xs, _ = frame.calibration.to_plane(np.array([300.0, 340.0]), np.array([240.0, 240.0]))
    assert (xs[1] - xs[0]) / 40 == pytest.approx(0.0156, abs=0.0005)
    assert abs(render.height_sensitivity(frame.calibration, 320.0, 240.0)) > 50
    assert np.unique(frame.truth.cols[frame.truth.saturated]).size >= 30


def test_electrode_burr_specular_weight_suppresses_the_glints(variant):
    bright, _ = _laser("electrode_burr", 4)
    dim, _ = _laser("electrode_burr", 4, specular_weight=0.1)
    assert dim.max() < 0.2 * bright.max()
    # The range check is the Python scene's (XML has no place for it).
    with pytest.raises(scene.SceneError, match="specular_weight"):
        scene.load(scene.resolve(scene.SCENES_DIR / "electrode_burr.py"), specular_weight=2.0)


# ------------------------------------------------------------------------------ translucent_block
def test_translucent_block_widens_the_line_below_the_surface(variant):
    """Subsurface light widens the block-top line and shifts it down; an absorbing medium does not."""
    width, tail = {}, {}
    for albedo in (0.9, 0.0):
        loaded = scene.load(scene.resolve("translucent_block"), spp=16, albedo=albedo, max_depth=12)
        cols, rows, h = _valid(truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]))
        top = (np.abs(h - 20.0) < 1e-6) & (np.abs(cols - 320) < 100)
        # Only the rows around the block-top line are read below: render just that band.
        band = (int(rows[top].min()) - 16, int(rows[top].max()) + 17)
        laser, _, _ = render.render_radiance(loaded, band=band)
        r = np.arange(laser.shape[0], dtype=np.float64)[:, None]
        img = laser[:, cols[top]].astype(np.float64) * (np.abs(r - rows[top]) <= 12)
        mu = (img * r).sum(0) / img.sum(0)
        width[albedo] = np.median(np.sqrt((img * (r - mu) ** 2).sum(0) / img.sum(0)))
        below = np.where((r - rows[top] >= 3) & (r - rows[top] <= 8), img, 0).sum()
        above = np.where((rows[top] - r >= 3) & (rows[top] - r <= 8), img, 0).sum()
        tail[albedo] = below / above
    assert width[0.9] > 1.1 * width[0.0]
    assert tail[0.9] > 1.5 * tail[0.0]

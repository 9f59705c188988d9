"""Ground truth by ray casting, calibration, and the profile target's promised structure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.pipeline.frames.frame import render_frame
from bench.render import radiance as render
from bench.render import scene, truth


@pytest.fixture(scope="module")
def loaded(variant):
    return scene.load(scene.resolve("profile_target"))


@pytest.fixture(scope="module")
def frame(variant):
    return render_frame(scene.resolve("profile_target"))


def _valid(table):
    keep = table.state == "valid"
    return table.cols[keep], table.rows[keep], table.height_mm[keep]


def test_truth_converges_below_a_thousandth_of_a_pixel(loaded):
    """Refined rows do not depend on the coarse sampling step (<= 1e-3 px)."""
    a = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0], row_step=1.0)
    b = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0], row_step=0.37)
    ca, ra, _ = _valid(a)
    cb, rb, _ = _valid(b)
    assert np.array_equal(ca, cb)
    assert np.max(np.abs(ra - rb)) < 1e-3


def test_belt_truth_matches_the_analytic_projection(loaded):
    """On the belt the truth equals the projection of the plane-plane intersection line."""
    cam, laser = loaded.camera, loaded.lasers[0]
    m = np.asarray(laser["to_world"])
    n, o = m[:3, 1], m[:3, 3]
    # Laser plane ∩ belt top (z = 0): y = (n·o - n_x x) / n_y.
    xs = np.array([-500.0, 500.0])
    pts = np.column_stack([xs, (n @ o - n[0] * xs) / n[1], np.zeros(2)])
    (c0, c1), (r0, r1) = cam.project(pts)
    cols, rows, h = _valid(truth.compute_truth(loaded.scene, cam, laser))
    belt = np.abs(h) < 1e-6
    expected = r0 + (cols[belt] - c0) * (r1 - r0) / (c1 - c0)  # a line projects to a line
    assert belt.sum() > 100
    assert np.max(np.abs(rows[belt] - expected)) < 1e-3


def test_calibration_maps_true_rows_to_true_heights(frame):
    cols, rows, h = _valid(frame.truth)
    assert np.max(np.abs(frame.calibration.height_mm(cols, rows) - h)) < 1e-3
    x, hh = frame.calibration.to_plane(cols, rows)
    back_c, back_r = frame.calibration.to_image(x, hh)
    assert np.max(np.abs(back_r - rows)) < 1e-6


def test_profile_target_structure(frame):
    """The scene's promises: belt near row 360, ~0.8 px/mm, apex 50 mm, bump 30 mm, a shadow gap
    of 25-50 columns and a clipped glint run of 30-70 columns near the apex."""
    t = frame.truth
    cols, rows, h = _valid(t)
    assert 355 <= np.median(rows[h < 0.5]) <= 365
    sens = render.height_sensitivity(frame.calibration, 320.0, 360.0)
    assert -0.9 < sens < -0.7
    assert h.max() == pytest.approx(50.0, abs=0.05)
    bump = h[(cols < 320) & (h > 5)]
    assert bump.max() == pytest.approx(30.0, abs=0.05)
    shadow = set(t.cols[t.state == "laser_shadow"]) - set(cols)
    assert 25 <= len(shadow) <= 50
    # The shadow lies right of the apex, on the far side from the laser.
    assert min(shadow) > cols[np.argmax(h)]
    sat = np.unique(t.cols[(t.state == "valid") & t.saturated])
    assert 25 <= len(sat) <= 80
    assert np.all(np.abs(sat - cols[np.argmax(h)]) < 60)


def test_noise_free_line_centre_agrees_with_truth_on_the_belt(variant, profile_module):
    """Centre of gravity of the rendered laser radiance vs the ray-cast row: median <= 0.02 px."""
    import mitsuba as mi

    d = profile_module.scene(spp=64)
    d["sensor"]["film"].update({"crop_offset_y": 330, "crop_height": 60})
    sc = mi.load_dict(d)
    laser = np.array(mi.render(sc, spp=64, seed=3))[..., -2]
    loaded = scene.load(scene.resolve("scenes/profile_target.py"))
    cols, rows, h = _valid(truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]))
    belt = (np.abs(h) < 1e-6) & (np.abs(rows - 360) < 10)
    r = np.arange(330, 390, dtype=np.float64)[:, None]
    win = np.abs(r - rows[belt][None, :]) <= 8
    img = laser[:, cols[belt]] * win
    centre = (img * r).sum(0) / img.sum(0)
    assert np.median(np.abs(centre - rows[belt])) <= 0.02


def test_default_exposure_puts_the_belt_near_220_over_30(frame):
    from bench.model import sensor

    expected = sensor.expected_counts(frame.laser, frame.ambient, frame.settings)
    cols, rows, h = _valid(frame.truth)
    belt = cols[(h < 0.5) & ~np.isin(cols, frame.truth.cols[frame.truth.saturated])]
    peaks = expected[:, belt].max(axis=0)
    assert 200 <= np.median(peaks) <= 235
    background = np.median(expected[100:200, belt])
    assert 25 <= background <= 35


def test_xml_and_python_scenes_are_the_same_scene(variant):
    a = render_frame(scene.resolve("scenes/profile_target.xml"), spp=4, seed=5)
    b = render_frame(scene.resolve("scenes/profile_target.py"), spp=4, seed=5)
    ca, ra, _ = _valid(a.truth)
    cb, rb, _ = _valid(b.truth)
    assert np.array_equal(ca, cb) and np.max(np.abs(ra - rb)) < 1e-4
    assert np.array_equal(a.truth.state, b.truth.state)
    rel = np.abs(a.laser - b.laser).sum() / a.laser.sum()
    assert rel < 1e-3
    assert np.mean(np.abs(a.frame.astype(float) - b.frame.astype(float))) <= 0.05


def test_camera_occlusion_is_reported(variant, profile_module):
    """A wall between the camera and the lit belt hides the line: camera_occluded, not valid."""
    import mitsuba as mi

    d = profile_module.scene(spp=1)
    T = mi.ScalarTransform4f
    # A plate 60 mm up, across the camera's sight line to the belt (y = -11 there) but clear of
    # the laser sheet (y = +5 there), over x in [-20, 20].
    d["wall"] = {
        "type": "rectangle",
        "to_world": T().translate([0, -11, 60]) @ T().scale([20, 5, 1]),
        "bsdf": {"type": "diffuse"},
    }
    sc = mi.load_dict(d)
    sensor = sc.sensors()[0]
    lasers = [e.geometry() for e in sc.emitters() if hasattr(e, "geometry")]
    t = truth.compute_truth(sc, sensor.camera_model(), lasers[0])
    occluded = np.unique(t.cols[t.state == "camera_occluded"])
    assert len(occluded) > 10
    assert not np.isin(occluded, t.cols[t.state == "valid"]).any()
    assert math.isfinite(t.rows[t.state == "camera_occluded"][0])


def test_no_diffuse_column_clips_without_a_glint(frame):
    """Only the glossy apex clips: every saturated column lies on the prism's rounded top."""
    cols, rows, h = _valid(frame.truth)
    sat = np.isin(cols, frame.truth.cols[frame.truth.saturated])
    assert np.all(h[sat] > 40)


def test_truth_validity_follows_the_laser_light_in_each_pixel(frame, loaded, monkeypatch):
    """A column is valid exactly when its pixels record laser light: at the laser-shadow edge the
    pixel's centre is shadowed but part of its width is lit (the frame shows ~15 % of a line
    there), so the truth calls it valid at the lit part's row; fully shadowed columns see no laser
    light at all. Judged at the centre alone, that edge column would be a shadow."""
    t = frame.truth
    seg = t.column_segments()
    rows = np.fmax.reduce(t.valid_crossings()[0], axis=1)  # NaN for a column with no crossing
    peak = frame.laser.max(axis=0)
    belt = np.median(peak[(seg == "normal") & (np.abs(rows - 360) < 2)])
    shadowed = np.nonzero(seg == "shadowed")[0]
    assert shadowed.size >= 20
    assert peak[shadowed].max() < 1e-3 * belt
    monkeypatch.setattr(truth, "FOOTPRINT_SAMPLES", 1)  # the pixel centre alone
    centre_only = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]).column_segments()
    partial = np.nonzero((seg == "normal") & (centre_only == "shadowed"))[0]
    assert partial.size >= 1
    # Nothing else changes (frame.truth also carries saturation flags, hence "shadowed" only).
    assert set(np.nonzero((seg == "shadowed") != (centre_only == "shadowed"))[0]) == set(partial)
    for c in partial:
        assert 0.02 * belt < peak[c] < 0.9 * belt  # a partly lit pixel
        # The lit part continues the line of its lit neighbours (linear extrapolation).
        step = 1 if seg[c + 1] == "normal" else -1
        assert abs(rows[c] - (2 * rows[c + step] - rows[c + 2 * step])) < 0.25

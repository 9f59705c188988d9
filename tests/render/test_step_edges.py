"""Occlusion along the scan against closed form, and the truth's ``edge`` state (scan_target)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from tests.helpers.paths import SCENES


@pytest.fixture(scope="module")
def target(variant):
    """scan_target loaded, with its step block movable along y (other parts moved out of sight)."""
    import mitsuba as mi

    from bench.render import scene

    sys.path.insert(0, str(SCENES))
    import scan_target

    loaded = scene.load(scene.resolve("scan_target"))
    params = mi.traverse(loaded.scene)
    rest = {k: np.array(params[k]).reshape(-1, 3) for k in params.keys() if k.endswith(".vertex_positions")}
    for key in rest:
        if not key.startswith(("belt", "step")):
            params[key] = (rest[key] + [0.0, 500.0, 0.0]).astype(np.float32).ravel()
    params.update()

    def move(shift):
        params["step.vertex_positions"] = (
            (rest["step.vertex_positions"] + [0.0, shift, 0.0]).astype(np.float32).ravel()
        )
        params.update()

    return loaded, move, scan_target


def _column_of(loaded, x, z=0.0):
    m = loaded.lasers[0]["to_world"]
    n, o = m[:3, 1], m[:3, 3]
    y = (n @ o - n[0] * x - n[2] * z) / n[1]
    col, _ = loaded.camera.project(np.array([x, y, z]))
    return int(round(float(col)))


def _belt_line_seen(loaded, move, shifts, col):
    """Per shift: does the centre-plane truth see the belt line (a valid crossing at z ~ 0) in ``col``."""
    from bench.render import truth

    out = []
    for s in shifts:
        move(s)
        t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0], step_edges=False)
        sel = (t.cols == col) & (t.state == "valid") & (np.abs(t.height_mm) < 0.5)
        out.append(bool(sel.any()))
    return np.array(out)


def test_occlusion_lengths_match_h_tan_theta_and_h_tan_alpha(target):
    """Behind the 20 mm block's faces across the scan the belt line is hidden from the camera over
    h·tanθ of travel and shadowed from the laser over h·tanα (θ: the chief ray to the belt line
    from the vertical in y-z, α: the sheet's slant), measured in 0.1 mm steps of travel."""
    loaded, move, st = target
    h, y0, length = st.STEP["height"], st.STEP["y_center"], st.STEP["size_y"]
    col = _column_of(loaded, st.STEP["x_center"])
    eye = loaded.camera.to_world[:3, 3]
    tan_theta = abs(eye[1]) / eye[2]  # the belt line is at y = 0 on the belt
    normal = loaded.lasers[0]["to_world"][:3, 1]
    tan_alpha = abs(normal[2] / normal[1])
    step = 0.1
    # Before the leading face (y0 + L/2 + shift) reaches the sheet: the block hides the belt line.
    lead = -(y0 + length / 2)
    shifts = np.arange(lead - h * tan_theta - 1.0, lead - 1e-6, step)
    hidden = (~_belt_line_seen(loaded, move, shifts, col)).sum() * step
    assert hidden == pytest.approx(h * tan_theta, abs=0.15)
    # After the trailing face (y0 - L/2 + shift) has passed the sheet: its top edge shadows the line.
    trail = -(y0 - length / 2)
    shifts = np.arange(trail + 1e-6, trail + h * tan_alpha + 1.0, step)
    shadow = (~_belt_line_seen(loaded, move, shifts, col)).sum() * step
    assert shadow == pytest.approx(h * tan_alpha, abs=0.15)
    assert h * tan_theta == pytest.approx(20 * math.tan(math.radians(10.6)), abs=0.05)
    assert h * tan_alpha == pytest.approx(20 * math.tan(math.radians(5.0)), abs=1e-6)


def test_edge_state_where_the_sheet_straddles_a_face(target):
    """Within the sheet's width (±1.5 w) of a face across the scan the column is ``edge``; well away
    from the faces it is not; edge rows keep the centre plane's crossing where it is valid."""
    from bench.render import truth
    from bench.render.step_edges import REACH

    loaded, move, st = target
    col = _column_of(loaded, st.STEP["x_center"])
    w = loaded.lasers[0]["waist_mm"]
    normal = loaded.lasers[0]["to_world"][:3, 1]
    # The shift that puts the trailing face's top edge on the (slanted) centre plane.
    trail = -(st.STEP["y_center"] - st.STEP["size_y"] / 2) + st.STEP["height"] * abs(normal[2] / normal[1])
    for shift, expect in (
        (trail - 0.3 * w, True),
        (trail + 0.5 * w, True),
        (trail - 5.0, False),
        (trail + 8.0, False),
    ):
        move(shift)
        t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
        seg = t.column_segments()
        assert (seg[col] == "edge") == expect, (shift, seg[col])
    move(trail - 0.3 * w)  # the centre plane still on the block's top: its crossing is kept
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    sel = (t.cols == col) & (t.state == "edge")
    assert np.isfinite(t.height_mm[sel]).any() and np.nanmax(t.height_mm[sel]) == pytest.approx(
        st.STEP["height"], abs=1e-3
    )
    assert REACH * w > 0


def test_extruded_targets_have_no_edge_columns(variant):
    """profile_target's parts run along the whole scan: the sheet's width never straddles a face."""
    from bench.render import scene, truth

    loaded = scene.load(scene.resolve("profile_target"))
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    assert t.segment_masks()["edge"].sum() == 0
    assert (t.state == "edge").sum() == 0


def test_sheet_half_width_grows_like_a_gaussian_beam():
    from bench.render.step_edges import sheet_half_width

    geo = {"waist_mm": 1.0, "wavelength_nm": 660.0, "waist_distance_mm": 400.0}
    z_r = math.pi * 1.0 / 660e-6
    assert sheet_half_width(geo, 400.0) == pytest.approx(1.0)
    assert sheet_half_width(geo, 400.0 + z_r) == pytest.approx(math.sqrt(2))


def test_the_trend_is_numpys_median_of_the_finite_steps():
    """The step edges' per-ray trend (and a range image's top windows, along the other axis)
    equals ``np.nanmedian`` bit for bit, NaN where no value is finite."""
    import warnings

    from bench.metrics.robust_stats import finite_median

    rng = np.random.default_rng(0)
    for rows in (1, 2, 3, 4, 5, 25):
        values = rng.normal(size=(rows, 3000))
        values[rng.random(values.shape) < 0.3] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # its All-NaN columns
            want = np.nanmedian(values, axis=0)
        np.testing.assert_array_equal(finite_median(values), want)
        np.testing.assert_array_equal(finite_median(values.T, axis=1), want)


def test_the_step_edges_fan_is_every_other_ray_of_the_truths_fan(target):
    """The truth casts its fan once (16 x W - 1 rays) and hands every other ray to the step edges:
    those are the 8 x W rays the step edges cast on their own, with the same hits, and the edge
    columns come out the same; a fan of another size is refused."""
    from bench.render import step_edges, truth
    from bench.render.fan_hits import cast_fan
    from bench.render.hits import SceneHits

    loaded, move, st = target
    normal = loaded.lasers[0]["to_world"][:3, 1]
    # The step block's trailing face on the sheet (as in the test above): edge columns exist.
    move(-(st.STEP["y_center"] - st.STEP["size_y"] / 2) + st.STEP["height"] * abs(normal[2] / normal[1]))
    hits, camera = SceneHits(loaded.scene), loaded.camera
    plane, W = truth.LaserPlane(loaded.lasers[0]), camera.width
    fine = cast_fan(hits, camera, plane, truth.FAN_RAYS_PER_COLUMN * W - 1, 1)
    own = cast_fan(hits, camera, plane, step_edges.FAN_RAYS_PER_COLUMN * W, 1)
    shared = fine.every(2)
    np.testing.assert_array_equal(shared.directions, own.directions)
    for name in ("frames", "ray", "points", "cols", "rows"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(own, name))
    edge = step_edges.edge_columns(hits, camera, plane, loaded.lasers[0], fan=shared)
    assert edge.any()
    np.testing.assert_array_equal(edge, step_edges.edge_columns(hits, camera, plane, loaded.lasers[0]))
    with pytest.raises(ValueError, match="fan of"):
        step_edges.edge_columns(hits, camera, plane, loaded.lasers[0], fan=fine)

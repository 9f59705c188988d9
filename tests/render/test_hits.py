"""The truth's first hits (float64 points on the hit triangle) and the closed-form step to a
crossing, against plain numpy geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.model.camera_model import CameraModel, look_at


def _tilted_square_scene(mi, tmp_path, corners, twin: bool = False):
    """A scene holding one square (two triangles) with the given (4, 3) corners, written as PLY by
    trimesh; with ``twin`` also a ``sphere`` far away (a shape that is not a triangle mesh; a
    ``rectangle`` or ``cube`` is one in Mitsuba 3)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices=corners, faces=[[0, 1, 2], [0, 2, 3]], process=False)
    path = tmp_path / "square.ply"
    mesh.export(path)
    scene = {"type": "scene", "square": {"type": "ply", "filename": str(path), "face_normals": True}}
    if twin:
        scene["far"] = {"type": "sphere", "center": [0.0, 0.0, -5000.0], "radius": 10.0}
    return mi.load_dict(scene)


CORNERS = np.array([[-50.0, -40.0, 3.0], [60.0, -40.0, 11.0], [60.0, 45.0, 17.0], [-50.0, 45.0, 9.0]])


def _plane_hit(origin, directions, corners):
    """Numpy oracle: where rays meet the plane of corners 0, 1, 2 (float64)."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    t = ((corners[0] - origin) @ n) / (directions @ n)
    return origin + t[:, None] * directions


def test_hits_lie_on_the_triangle_plane_in_float64(mi, tmp_path):
    from bench.render.hits import SceneHits

    scene = _tilted_square_scene(mi, tmp_path, CORNERS)
    hits = SceneHits(scene)
    assert hits.exact
    rng = np.random.default_rng(3)
    origin = np.array([5.0, -3.0, 400.0])
    targets = np.column_stack([rng.uniform(-45, 55, 500), rng.uniform(-35, 40, 500), np.zeros(500)])
    d = targets - origin
    d /= np.linalg.norm(d, axis=1)[:, None]
    valid, p, n = hits.first(origin, d)
    assert valid.all()
    # The square is planar: both triangles share the oracle's plane (its corners are exact in
    # float32, so the scene holds the same plane).
    np.testing.assert_allclose(p, _plane_hit(origin, d, CORNERS), rtol=0, atol=1e-9)
    normal = np.cross(CORNERS[1] - CORNERS[0], CORNERS[2] - CORNERS[0])
    np.testing.assert_allclose(np.abs(n @ (normal / np.linalg.norm(normal))), 1.0, atol=1e-12)
    # A ray that misses is invalid, with NaN point and normal.
    valid, p, n = hits.first(origin, np.array([[0.0, 0.0, 1.0]]))
    assert not valid[0] and np.isnan(p).all() and np.isnan(n).all()


def test_a_scene_with_other_shapes_takes_the_surface_interaction(mi, tmp_path):
    """With a non-mesh shape in the scene every ray takes the full surface interaction: the same
    hits to float32 precision (the plane of a float32 point and normal)."""
    from bench.render.hits import SceneHits

    hits = SceneHits(_tilted_square_scene(mi, tmp_path, CORNERS, twin=True))
    assert not hits.exact
    origin = np.array([5.0, -3.0, 400.0])
    d = np.array([[0.01, 0.02, -1.0], [-0.05, 0.04, -1.0], [0.0, 0.0, 1.0]])
    d /= np.linalg.norm(d, axis=1)[:, None]
    valid, p, _ = hits.first(origin, d)
    assert valid.tolist() == [True, True, False]
    np.testing.assert_allclose(p[:2], _plane_hit(origin, d[:2], CORNERS), rtol=0, atol=1e-3)


def test_occlusion_ignores_the_surfaces_a_segment_ends_on(mi, tmp_path):
    from bench.render.hits import SceneHits

    hits = SceneHits(_tilted_square_scene(mi, tmp_path, CORNERS))
    on_square = _plane_hit(np.array([0.0, 0.0, 400.0]), np.array([[0.0, 0.0, -1.0]]), CORNERS)
    above, below = np.array([[0.0, 0.0, 300.0]]), np.array([[0.0, 0.0, -300.0]])
    assert hits.occluded(on_square, above).tolist() == [False]
    assert hits.occluded(above, below).tolist() == [True]


@pytest.fixture
def camera():
    return CameraModel(
        to_world=look_at([0.0, -100.0, 380.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        focal_length=8.0,
        f_number=4.0,
        focus_distance=390.0,
        tilt_deg=3.0,
        pixel_pitch_um=6.0,
        width=640,
        height=480,
    )


def test_the_closed_form_row_puts_the_chief_ray_on_both_planes(camera):
    """At the returned row, the chief ray's hit on plane a lies on plane b (numpy oracle)."""
    rng = np.random.default_rng(5)
    n = 200
    cols = rng.uniform(0, 639, n)
    normal_a = rng.normal(size=(n, 3)) + [0.0, 0.0, 3.0]
    point_a = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-5, 30, n)])
    normal_b = np.array([0.0, 0.97, 0.24])  # a laser-like plane across the view
    point_b = np.array([0.0, 0.0, 0.0])
    rows = camera.chief_row_on_planes(cols, point_a, normal_a, point_b, normal_b)
    ok = np.isfinite(rows)
    assert ok.sum() > 150
    origin, d = camera.chief_rays(cols[ok], rows[ok])
    t = np.sum((point_a[ok] - origin) * normal_a[ok], axis=1) / np.sum(d * normal_a[ok], axis=1)
    assert (t > 0).all()
    on_a = origin + t[:, None] * d
    np.testing.assert_allclose((on_a - point_b) @ normal_b, 0.0, atol=1e-8)


def test_a_line_behind_the_lens_has_no_row(camera):
    eye = camera.to_world[:3, 3]
    # Both planes pass only through points behind the camera along its axis.
    axis = camera.to_world[:3, 2]
    behind = eye - 500.0 * axis
    rows = camera.chief_row_on_planes([320.0], behind, axis, behind + [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    assert math.isnan(rows[0])


def test_numpy_inputs_are_handed_to_dr_jit_aligned_so_a_kernel_compiles_once(mi):
    """Dr.Jit reads a numpy buffer where it lies and compiles an unaligned load for one that is not
    aligned to its vector width. ``jit_array`` copies such a buffer to an aligned one: the same
    kernel over a misaligned and an aligned input is then one cached kernel, with the same values."""
    import drjit as dr

    from bench.render.hits import JIT_ALIGNMENT, jit_array

    raw = np.arange(4099, dtype=np.float64) * 0.25
    misaligned = next(raw[k : k + 4096] for k in range(8) if raw[k:].ctypes.data % JIT_ALIGNMENT)
    aligned = jit_array(mi.Float64, misaligned.copy(), np.float64)
    shifted = jit_array(mi.Float64, misaligned, np.float64)
    np.testing.assert_array_equal(shifted.numpy(), misaligned)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        for x in (aligned, shifted):
            dr.eval(dr.fma(x, 3.0, dr.opaque(mi.Float64, 1.0)) * x)
        history = [k for k in dr.kernel_history() if k["size"] == 4096]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert len(history) == 2 and len({k["hash"] for k in history}) == 1

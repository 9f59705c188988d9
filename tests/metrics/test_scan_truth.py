"""Scan truth helpers: per-pixel states, edge-aware hole counts, cloud-to-mesh distances."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bench.metrics import scan_truth
from bench.metrics.range_scores import compare
from bench.model.truthtable import TruthTable


def test_frame_truth_heights_edges_and_states():
    t = TruthTable(
        cols=np.array([0, 1, 1, 2, 3, 4]),
        rows=np.array([10.0, 11.0, np.nan, np.nan, 12.0, np.nan]),
        height_mm=np.array([1.0, 2.0, np.nan, 0.0, 5.0, np.nan]),
        state=np.array(["valid", "edge", "edge", "camera_occluded", "edge", "no_target"]),
        saturated=np.zeros(6, dtype=bool),
    )
    h, edge, state = scan_truth.frame_truth(t, 5)
    assert np.allclose(h[[0, 1, 3]], [1.0, 2.0, 5.0]) and np.isnan(h[[2, 4]]).all()
    assert edge.tolist() == [False, True, False, True, False]
    names = [scan_truth.STATE_ORDER[i] for i in state]
    assert names == ["valid", "edge", "camera_occluded", "edge", "no_target"]
    assert scan_truth.truth_states(np.array([state, state])) == {
        "edge": 4,
        "valid": 2,
        "laser_shadow": 0,
        "camera_occluded": 2,
        "no_target": 2,
    }


def test_edge_pixels_are_neither_filled_nor_false_holes():
    truth = np.array([[1.0, np.nan, np.nan, 2.0]])
    measured = np.array([[1.0, 5.0, 3.0, np.nan]])
    plain = compare(measured, truth)
    assert plain["filled_holes"] == 2 and plain["false_holes"] == 1
    edge = np.array([[False, True, False, True]])
    s = compare(measured, truth, edge)
    assert s["filled_holes"] == 1 and s["false_holes"] == 0 and s["true_holes"] == 1
    assert s["edge_pixels"] == 2 and s["edge"]["measured"] == 1 and s["filled_hole_rate"] == 1.0


def test_cloud_to_mesh_is_exact_and_follows_the_riding_meshes():
    box = trimesh.creation.box(extents=(10.0, 10.0, 4.0))
    box.apply_translation((0.0, 0.0, 2.0))
    belt = trimesh.creation.box(extents=(100.0, 100.0, 2.0))
    belt.apply_translation((0.0, 0.0, -1.0))
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-20, 20, 500), rng.uniform(-20, 20, 500), rng.uniform(-1, 6, 500)])
    # Brute force over all triangles of both meshes, the box shifted by 3 mm along y.
    tris = np.concatenate([belt.triangles, box.triangles + [0.0, 3.0, 0.0]])
    brute = np.array(
        [
            np.linalg.norm(
                trimesh.triangles.closest_point(tris, np.repeat(p[None], len(tris), 0)) - p, axis=1
            ).min()
            for p in pts
        ]
    )
    got = scan_truth.cloud_to_mesh(
        pts[None], np.array([3.0]), [(belt.vertices, belt.faces)], [(box.vertices, box.faces)]
    )
    assert got["points"] == 500
    assert got["mean"] == pytest.approx(brute.mean(), abs=1e-9)
    assert got["max"] == pytest.approx(brute.max(), abs=1e-9)
    empty = scan_truth.cloud_to_mesh(np.full((1, 2, 3), np.nan), np.zeros(1), [], [])
    assert empty["points"] == 0 and np.isnan(empty["mean"])


def test_nearest_triangle_is_exact_on_many_long_thin_triangles():
    """A finely tessellated arc extruded 200 mm (long slivers, many nodes of the search) against
    brute force over every triangle, for points on, near and far from it."""
    arc = trimesh.creation.cylinder(radius=15.0, height=200.0, sections=256)
    arc.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    assert len(arc.faces) > 20 * scan_truth.NODE_TRIANGLES
    rng = np.random.default_rng(7)
    on = arc.sample(150, seed=3) + rng.normal(0.0, 0.05, (150, 3))
    pts = np.concatenate([on, rng.uniform(-120, 120, (150, 3))])
    tris = arc.triangles
    brute = np.array(
        [
            np.linalg.norm(
                trimesh.triangles.closest_point(tris, np.repeat(p[None], len(tris), 0)) - p, axis=1
            ).min()
            for p in pts
        ]
    )
    got = scan_truth._NearestTriangle([(arc.vertices, arc.faces)]).distance(pts)
    np.testing.assert_allclose(got, brute, rtol=0, atol=1e-9)

"""A scan's truth cast a batch of frames at a time (``MovingHits``, ``compute_truths``) against the
per-frame truth on the scene the belt has moved (the truth every other oracle test checks)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.metrics import scan_truth
from bench.pipeline.jobs import scan
from bench.render import radiance, scene, truth
from bench.render.hits import MovingHits, SceneHits, mesh_scene
from bench.render.truth_batches import MAX_BATCH_FRAMES, ScanTruths, _all_meshes, batch_frames


@pytest.fixture(scope="module")
def scan_case(variant):
    """scan_target, its riding shapes, 7 frames of its default scan (shifts, mm) and their band:
    the belt alone, blocks under the sheet with shadows, occluded lit points and empty columns."""
    loaded = scene.load(scene.resolve("scan_target"))
    params, moving = scan._moving_shapes(loaded)
    rest = scan_truth.scene_meshes(params)
    riding = {key.split(".")[0] for key in moving}
    shifts = np.array([-24.75, -17.25, 15.25, 25.25, 0.25, -49.75, 7.75])
    row0, row1 = radiance.laser_band(loaded, sweeps={name: (-49.75, 49.75) for name in riding})
    yield loaded, params, moving, rest, riding, shifts, (float(row0), float(row1 - 1))
    scan._move(params, moving, 0.0)


def _per_frame(loaded, params, moving, shifts, row_range):
    tables = []
    for shift in shifts:
        scan._move(params, moving, shift)
        tables.append(truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0], row_range=row_range))
    return tables


def test_batched_truth_is_the_per_frame_truth(scan_case):
    """Every state of every column equal, rows and heights within 1e-5 (px, mm: the moved scene's
    vertices are rounded to float32 after the shift, the batch's before it), in batches that split
    the frames unevenly; the frames exercise every state."""
    loaded, params, moving, rest, riding, shifts, band = scan_case
    want = _per_frame(loaded, params, moving, shifts, band)
    scan._move(params, moving, 123.0)  # the batch does not read the scene's current state
    truths = ScanTruths(loaded, rest, riding, shifts, band)
    assert truths.batched
    truths.batch = 3  # batches of 3, 3 and 1 frames
    got = [truths.table(k) for k in range(len(shifts))]
    states = set()
    for a, b in zip(want, got, strict=True):
        assert np.array_equal(a.cols, b.cols)
        assert np.array_equal(a.state.astype(str), b.state.astype(str))
        np.testing.assert_allclose(b.rows, a.rows, rtol=0, atol=1e-5)
        np.testing.assert_allclose(b.height_mm, a.height_mm, rtol=0, atol=1e-5)
        states |= set(a.state.astype(str))
    assert states == {"valid", "edge", "laser_shadow", "camera_occluded", "no_target"}


def test_a_peeked_frame_is_cast_in_the_batch_the_scan_casts(scan_case, monkeypatch):
    """A scan peeks at its middle frame (the render-noise estimate) before frame 0: the batches
    cast are the scan's own (no extra rays), and every table is the one an unpeeked scan gets."""
    loaded, params, moving, rest, riding, shifts, band = scan_case
    plain = ScanTruths(loaded, rest, riding, shifts, band)
    plain.batch = 3
    want = [plain.table(k) for k in range(len(shifts))]
    truths = ScanTruths(loaded, rest, riding, shifts, band)
    truths.batch = 3
    cast = []
    original = ScanTruths._cast
    monkeypatch.setattr(ScanTruths, "_cast", lambda self, first: (cast.append(first), original(self, first)))
    peeked = truths.peek(4)
    assert cast == [3] and truths.peek(4) is peeked  # frames 3-5, kept for the scan
    got = [truths.table(k) for k in range(len(shifts))]
    assert cast == [3, 0, 6] and got[4] is peeked
    for a, b in zip(want, got, strict=True):
        assert np.array_equal(a.state.astype(str), b.state.astype(str))
        assert np.array_equal(a.rows, b.rows, equal_nan=True)


def test_a_peeked_frame_without_batching_is_cast_once(scan_case, monkeypatch):
    """Scenes the batch cannot hold cast each frame's truth on the moved scene: a peeked frame's
    table is kept for the scan's own call, not cast again."""
    loaded, params, moving, rest, riding, shifts, band = scan_case
    truths = ScanTruths(loaded, rest, riding, shifts, band)
    truths.batched = False
    calls = []
    original = truth.compute_truth
    monkeypatch.setattr(truth, "compute_truth", lambda *a, **k: (calls.append(1), original(*a, **k))[1])
    scan._move(params, moving, shifts[4])
    peeked = truths.peek(4)
    assert truths.peek(4) is peeked and truths.table(4) is peeked and len(calls) == 1
    assert truths.table(4) is not peeked and len(calls) == 2  # taken: a later call casts again


def test_moving_hits_answer_as_the_moved_scene(scan_case):
    """First hits, occlusion and the distance of rays each in its own frame, against a
    ``SceneHits`` of that frame's moved scene."""
    import drjit as dr
    import mitsuba as mi

    loaded, params, moving, rest, riding, shifts, _ = scan_case
    hits = MovingHits(
        {k: v for k, v in rest.items() if k not in riding},
        {k: v for k, v in rest.items() if k in riding},
        shifts,
    )
    rng = np.random.default_rng(5)
    origin = loaded.camera.to_world[:3, 3]
    targets = np.column_stack([rng.uniform(-60, 60, 400), rng.uniform(-30, 30, 400), np.zeros(400)])
    dirs = targets - origin
    frames = rng.integers(0, len(shifts), 400)
    valid, p, n = hits.first(origin, dirs, frames)
    blocked = hits.occluded(targets, origin, frames)
    tiled = hits.first_in_every_frame(origin, dirs[:50], len(shifts))
    ray = mi.Ray3f(mi.Point3f(*map(float, origin)), mi.Vector3f(np.ascontiguousarray(dirs[:50].T)))
    distance = hits.distance_in_every_frame(ray, len(shifts)).numpy().reshape(len(shifts), 50)
    for k, shift in enumerate(shifts):
        scan._move(params, moving, shift)
        still = SceneHits(loaded.scene)
        mine = frames == k
        v, q, m = still.first(origin, dirs[mine])
        assert np.array_equal(v, valid[mine])
        np.testing.assert_allclose(p[mine][v], q[v], atol=1e-5)
        np.testing.assert_allclose(np.abs(np.sum(n[mine][v] * m[v], axis=1)), 1.0, atol=1e-9)
        assert np.array_equal(still.occluded(targets[mine], origin), blocked[mine])
        v, q, _ = still.first(origin, dirs[:50])
        assert np.array_equal(tiled[0][k * 50 : (k + 1) * 50], v)
        np.testing.assert_allclose(tiled[1][k * 50 : (k + 1) * 50][v], q[v], atol=1e-5)
        t = still.first_distance(ray).numpy()
        np.testing.assert_allclose(distance[k], t, rtol=1e-5)
    assert valid.any() and blocked.any() and not blocked.all()
    dr.sync_thread()


def test_batches_are_bounded_and_other_shapes_keep_the_per_frame_truth(mi):
    assert batch_frames(66, 640) == 49  # profile_target's band: ~2M coarse rays a batch
    assert batch_frames(480, 2048) == 2 and batch_frames(4000, 4000) == 1
    assert batch_frames(1, 10) == MAX_BATCH_FRAMES
    square = {"square": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))}
    meshes = mesh_scene(square)
    assert _all_meshes(meshes, square) and not _all_meshes(meshes, {})
    sphere = mi.load_dict({"type": "scene", "s": {"type": "sphere"}, "m": meshes.shapes()[0]})
    assert not _all_meshes(sphere, square)

"""Ray casts for the truth: shifted rays against moved meshes, and a scan's batched truth against
the truth of each frame cast in the moved scene."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bench.render import radiance as render
from bench.render import scene, truth
from bench.render.ray_cast import Tracer, mesh_scene


def _box(center, extents):
    m = trimesh.creation.box(extents=extents).apply_translation(center)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def test_a_shifted_ray_meets_the_riding_mesh_where_the_moved_mesh_is(variant):
    """Two frames with the block shifted 7 mm and -31 mm along y: first hits, normals and
    occlusion equal those of scenes whose block was moved, and the static belt is met unshifted."""
    belt = _box((0, 0, -5), (400, 400, 10))
    block = _box((0, 0, 10), (40, 20, 20))
    rng = np.random.default_rng(3)
    n = 4000
    origins = np.column_stack([rng.uniform(-60, 60, n), rng.uniform(-60, 60, n), np.full(n, 300.0)])
    dirs = np.column_stack([rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), -np.ones(n)])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    shifts = [7.0, -31.0]
    frames = rng.integers(0, 2, n)
    tracer = Tracer(mesh_scene({"belt": belt}), mesh_scene({"block": block}), shifts)
    valid, p, normal = tracer.intersect(origins, dirs, frames)
    targets = origins + dirs * 400.0
    blocked = tracer.occluded(origins, targets, frames)
    for k, shift in enumerate(shifts):
        moved = (block[0] + [0.0, shift, 0.0], block[1])
        want_valid, want_p, want_n = Tracer(mesh_scene({"belt": belt, "block": moved})).intersect(
            origins[frames == k], dirs[frames == k]
        )
        assert np.array_equal(valid[frames == k], want_valid)
        assert np.abs(p[frames == k] - want_p).max() < 1e-3
        assert np.abs(np.abs(normal[frames == k]) - np.abs(want_n)).max() < 1e-5
        want_blocked = Tracer(mesh_scene({"belt": belt, "block": moved})).occluded(
            origins[frames == k], targets[frames == k]
        )
        assert np.array_equal(blocked[frames == k], want_blocked)
    # The block's top (z = 20) is hit in both frames, and where it stands depends on the frame.
    top = valid & (np.abs(p[:, 2] - 20.0) < 1e-3)
    assert top[frames == 0].sum() > 50 and top[frames == 1].sum() > 50
    for k, shift in enumerate(shifts):
        y = p[top & (frames == k), 1]
        assert y.min() >= shift - 10 - 1e-3 and y.max() <= shift + 10 + 1e-3


@pytest.mark.parametrize("name", ["profile_target", "scan_target"])
def test_the_batched_truth_of_a_scan_is_each_frame_cast_in_the_moved_scene(variant, name):
    """Frames cast together from the meshes at rest against each frame's truth after moving the
    meshes (the scan's old path): the same crossings, states, rows and heights (float32 ray
    rounding apart), in frames where objects enter, stand and leave."""
    from bench.metrics import scan_truth
    from bench.pipeline.jobs.scan import _move, _moving_shapes
    from bench.pipeline.jobs.scan_truth_ahead import truth_ahead

    loaded = scene.load(scene.resolve(name))
    params, moving = _moving_shapes(loaded)
    rest = scan_truth.scene_meshes(params)
    riding = {key.split(".")[0] for key in moving}
    shifts = [-95.0, -30.0, 0.0, 42.5]
    band = render.laser_band(loaded, sweeps={r: (min(shifts), max(shifts)) for r in riding})
    rows = (float(band[0]), float(band[1] - 1))
    truth_of = truth_ahead(loaded, rest, riding, rows, shifts)
    batched = [truth_of(k) for k in range(len(shifts))]
    assert truth_of.cast_s > 0
    for k, shift in enumerate(shifts):
        _move(params, moving, shift)
        want = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0], row_range=rows)
        got = batched[k]
        assert np.array_equal(got.cols, want.cols), f"frame {k}: other crossings"
        # A column whose sheet straddles a step exactly at the edge threshold may flip (float32).
        flipped = np.flatnonzero(got.state != want.state)
        assert len(flipped) <= 2
        assert set(got.state[flipped]) | set(want.state[flipped]) <= {"edge", "no_target"}
        same = got.state == want.state
        assert np.nanmax(np.abs(got.rows - want.rows)[same]) < 1e-3
        assert np.nanmax(np.abs(got.height_mm - want.height_mm)[same]) < 1e-3
        assert np.array_equal(np.isnan(got.rows), np.isnan(want.rows))

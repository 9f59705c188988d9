"""A scan's rectified range image and cloud against the part itself: the top surface rasterised
from the posed mesh with plain numpy (``tests/helpers/oracle.py``), not the bench's ray caster.

The part is a user's, built from boxes: a 12 mm plate with a through-hole, a 20 mm step on +x and
a 17 mm marker block at +y (a mirrored cloud would put the marker at -y)."""

import json

import numpy as np
import pytest
import trimesh

from bench.metrics import point_cloud
from bench.metrics.rangeimage import RangeImage
from tests.helpers.cli import laserbench_inprocess
from tests.helpers.oracle import top_surface


def _box(x0, x1, y0, y1, z0, z1):
    b = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    b.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
    return b


@pytest.mark.slow  # a design and a 40-frame rendered scan (~15 s on 2 cores)
def test_a_designed_part_scans_where_the_mesh_is(tmp_path):
    part = trimesh.util.concatenate(
        [
            _box(-40, -26, -25, 25, 0, 12),
            _box(-14, 40, -25, 25, 0, 12),
            _box(-26, -14, -25, -6, 0, 12),
            _box(-26, -14, 6, 25, 0, 12),
            _box(10, 40, -25, 25, 12, 20),
            _box(-38, -28, 12, 22, 12, 17),
        ]
    )
    part.export(tmp_path / "plate.stl")
    d, s = tmp_path / "design", tmp_path / "scan"
    env = {"LASERBENCH_CACHE": tmp_path / "cache"}
    args = ["--part", tmp_path / "plate.stl", "--units", "mm", "--angle", "30", "--standoff", "200"]
    rc, _, err = laserbench_inprocess("design", d, *args, "--fov", "120", "--range", "40", env=env)
    assert rc == 0, err
    posed = part.copy()
    posed.apply_transform(np.asarray(json.loads((d / "design.json").read_text())["part_to_world"]))
    lookup = top_surface(posed.vertices, posed.faces)
    scan = ["scan", d / "scene.xml", "--frames", "60", "--step", "1.0", "--spp", "4", "--out", s]
    rc, _, err = laserbench_inprocess(*scan, env=env)
    assert rc == 0, err
    # The rectified range image at its metric (x, y).
    image = RangeImage.read_png(s / "range.png", s / "range.json")
    rows, cols = np.nonzero(image.valid)
    z = image.heights_mm[rows, cols]
    truth, edge = lookup(image.x_mm[cols], image.y_mm[rows])
    on_part = (truth > 1.0) & ~edge
    err_mm = np.abs(z - truth)[on_part]
    assert err_mm.size > 1000
    assert np.median(err_mm) <= 0.05 and np.percentile(err_mm, 95) <= 0.25
    assert not np.any((z < -0.5) & ~edge)  # nothing below the belt
    # The cloud overlays the posed part, and the marker is where the part has it.
    pts = point_cloud.read_ply(s / "cloud.ply")
    truth, edge = lookup(pts["x"], pts["y"])
    on_part = (truth > 1.0) & ~edge
    assert np.median(np.abs(pts["z"] - truth)[on_part]) <= 0.05
    marker = np.abs(pts["z"] - 17.0) < 0.15
    marker_y = posed.vertices[np.abs(posed.vertices[:, 2] - 17.0) < 1e-6][:, 1].mean()
    assert marker.sum() > 20 and abs(np.median(pts["y"][marker]) - marker_y) <= 1.5
    # The step's top is 30 mm wide in x (a perspective-scaled x would read it ~10 % wide).
    step = np.abs(pts["z"] - 20.0) < 0.15
    width = np.percentile(pts["x"][step], 99.9) - np.percentile(pts["x"][step], 0.1)
    assert abs(width - 30.0) <= 0.5


@pytest.mark.slow  # 30 frames of scan_target (~10 s on 2 cores)
def test_scan_target_range_image_matches_its_meshes(tmp_path):
    import mitsuba as mi

    from bench.metrics.scan_truth import scene_meshes
    from bench.pipeline.jobs.scan import run_scan
    from bench.render import scene

    source = scene.resolve("scan_target")
    result = run_scan(
        source, frames=30, step_mm=1.0, start_mm=-15.0, extractor="gaussian", cache_root=tmp_path
    )
    loaded = scene.load(source)
    meshes = [m for name, m in scene_meshes(mi.traverse(loaded.scene)).items() if "belt" not in name]
    offset = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    lookup = top_surface(
        np.vstack([v for v, _ in meshes]),
        np.vstack([f + o for (_, f), o in zip(meshes, offset, strict=True)]),
    )
    image = result.range_image
    rows, cols = np.nonzero(image.valid)
    truth, edge = lookup(image.x_mm[cols], image.y_mm[rows])
    on_part = (truth > 1.0) & ~edge
    err_mm = np.abs(image.heights_mm[rows, cols] - truth)[on_part]
    med, p95 = np.median(err_mm), np.percentile(err_mm, 95)
    print(f"scan_target against its meshes: median {med:.3f}, p95 {p95:.3f} mm")
    assert err_mm.size > 1000
    # scan_target's lines are noisier than the designed part's (0.1 mm mean |err| against its own
    # ray-cast truth too): measured 0.065 mm median and 0.281 mm p95 here, above the designed
    # part's 0.05 and 0.25 mm.
    assert med <= 0.08 and p95 <= 0.35

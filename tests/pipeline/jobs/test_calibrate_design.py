"""A designed sensor calibrates from its own target: ``design DIR`` writes ``DIR/target.xml``,
``calibrate DIR/target.xml --out CAL`` fits a homography whose heights match the design's camera
model (the oracle: chief rays of the float64 camera model meeting the laser plane y = 0, not the
bench's ``laser_plane_calibration``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bench.model.camera_model import CameraModel
from tests.helpers.cli import laserbench_inprocess


def _design(tmp_path):
    part = trimesh.creation.box(extents=(60.0, 40.0, 15.0))
    part.apply_translation((0.0, 0.0, 7.5))
    part.export(tmp_path / "plate.stl")
    d = tmp_path / "d"
    rc, _, err = laserbench_inprocess(
        "design", d, "--part", tmp_path / "plate.stl", "--units", "mm", "--angle", "30",
        "--standoff", "200", "--fov", "120", "--range", "40",
    )  # fmt: skip
    assert rc == 0, err
    return d, json.loads((d / "design.json").read_text())


def test_target_treads_span_the_range_and_are_all_seen(variant, tmp_path):
    """Ray-cast truth of the target (no render): every tread shows the line at its own height,
    with no laser shadow or occlusion, over at least 20 columns inside its margins."""
    from bench.pipeline.jobs.calibrate import target_margin_mm, target_treads
    from bench.render import scene, truth

    d, doc = _design(tmp_path)
    source = scene.resolve(d / "target.xml")
    assert source.name == "plate_target"
    treads = target_treads(source)
    margin = target_margin_mm(source)
    assert treads[:, 2].min() == 0.0 and treads[:, 2].max() == pytest.approx(0.95 * 40.0)
    assert len(np.unique(treads[:, 2])) == len(treads) == 7
    loaded = scene.load(source, spp=1)
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    valid = t.state == "valid"
    origin, rays = loaded.camera.chief_rays(t.cols[valid], t.rows[valid])
    heights = t.height_mm[valid]
    for x0, x1, h in treads:
        s = (h - origin[2]) / rays[:, 2]
        x = origin[0] + s * rays[:, 0]
        inside = (x >= x0 + margin) & (x <= x1 - margin)
        assert inside.sum() >= 20, (x0, x1, h)
        assert np.allclose(heights[inside], h, atol=1e-6), (x0, x1, h)


def test_calibrate_a_designed_sensor_matches_its_camera_model(variant, tmp_path):
    from bench.model.user_calibration import load_calibration

    d, doc = _design(tmp_path)
    cal = tmp_path / "cal"
    rc, _, err = laserbench_inprocess("calibrate", d / "target.xml", "--out", cal)
    assert rc == 0 and "rms" in err, err
    saved = json.loads((cal / "calibration.json").read_text())
    assert saved["rms_mm"] <= 0.1 and saved["n_pairs"] > 300
    fitted = load_calibration(cal / "calibration.json")
    camera = CameraModel(
        np.array(doc["camera_to_world"]),
        doc["focal_length_mm"],
        doc["f_number"],
        doc["focus_distance_mm"],
        doc["tilt_deg"],
        doc["inputs"]["pixel_um"],
        doc["inputs"]["width_px"],
        doc["inputs"]["height_px"],
    )
    # Points on the laser plane across the measuring range and the field of view.
    xs, zs = np.meshgrid(np.linspace(-45.0, 45.0, 7), np.linspace(0.0, 40.0, 9))
    cols, rows = camera.project(np.stack([xs, np.zeros_like(xs), zs], -1))
    x_fit, z_fit = fitted.to_plane(cols, rows)
    assert np.max(np.abs(z_fit - zs)) < 0.05
    assert np.max(np.abs(x_fit - xs)) < 0.1
    assert np.allclose(fitted.height_mm(cols, rows), z_fit)

"""`laserbench design`: the figures come from the camera model, and the designed scene renders them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from bench.model.camera_model import CameraModel
from bench.pipeline.jobs.design import Datasheet, DesignError, design


def _part(path, scale=1.0):
    b = trimesh.creation.box(extents=(40 * scale, 40 * scale, 20 * scale))
    b.apply_translation((0, 0, 10 * scale))
    b.export(path)
    return path


def _camera(doc, sheet):
    return CameraModel(
        np.array(doc["camera_to_world"]),
        doc["focal_length_mm"],
        doc["f_number"],
        doc["focus_distance_mm"],
        doc["tilt_deg"],
        sheet.pixel_um,
        sheet.width_px,
        sheet.height_px,
    )


def test_design_figures_agree_with_the_camera_model(tmp_path):
    sheet = Datasheet(_part(tmp_path / "part.stl"), angle_deg=30.0, standoff_mm=300.0)
    doc = design(sheet, tmp_path / "d")
    for name in ("scene.xml", "scene.py", "design.json", "belt.ply", "part.ply"):
        assert (tmp_path / "d" / name).is_file()
    assert json.loads((tmp_path / "d" / "design.json").read_text())["tilt_deg"] == doc["tilt_deg"]
    cam = _camera(doc, sheet)
    _, rows = cam.project(np.array([[0.0, 0.0, doc["range_mm"][1]], [0.0, 0.0, 0.0], [0.0, 0.0, 20.0]]))
    assert rows[:2] == pytest.approx(doc["rows_of_range"], abs=1e-9)
    assert rows[2] == pytest.approx(sheet.height_px / 2 - 0.5, abs=1e-6)  # mid-range at the centre
    # Tilt from the Scheimpflug relation tan(beta) = m tan(alpha), alpha = 90 - angle.
    m = doc["magnification"]
    assert np.degrees(np.arctan(m * np.tan(np.radians(60.0)))) == pytest.approx(doc["tilt_deg"], abs=0.05)
    assert doc["focus_distance_mm"] == pytest.approx(300.0)
    assert doc["fov_mm"] == pytest.approx(80.0) and doc["mm_per_px_x"] == pytest.approx(80.0 / 640, rel=0.02)


def test_design_rejects_what_cannot_be_built(tmp_path):
    part = _part(tmp_path / "part.stl")
    with pytest.raises(DesignError, match="--angle"):
        design(Datasheet(part, angle_deg=0.0), tmp_path / "a")
    with pytest.raises(DesignError, match="outside the sensor's 480 rows"):
        design(Datasheet(part, range_mm=400.0, fov_mm=30.0), tmp_path / "b")


def test_designed_scenes_render_the_stated_sensitivity(variant, tmp_path):
    """scene.xml and scene.py give the same truth; belt and part land at the designed rows."""
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene

    sheet = Datasheet(_part(tmp_path / "part_m.stl", 0.001), units="m", angle_deg=30.0, standoff_mm=300.0)
    doc = design(sheet, tmp_path / "d")
    truths = {}
    for name in ("scene.xml", "scene.py"):
        frame = produce_frame(scene.resolve(tmp_path / "d" / name), spp=4)
        t = frame.truth
        truths[name] = {
            int(c): (r, h)
            for c, r, h, s in zip(t.cols, t.rows, t.height_mm, t.state, strict=True)
            if s == "valid"
        }
        assert frame.meta["exposure"]["mode"] == "auto"
    a, b = truths["scene.xml"], truths["scene.py"]
    common = sorted(set(a) & set(b))
    assert len(common) > 100 and max(abs(a[c][0] - b[c][0]) for c in common) < 0.01
    top = [r for r, h in a.values() if abs(h - 20.0) < 1e-3]
    belt = [r for r, h in a.values() if abs(h) < 1e-3]
    assert np.median(belt) == pytest.approx(doc["rows_of_range"][1], abs=0.05)
    cam = _camera(doc, sheet)
    _, (r20,) = cam.project(np.array([[0.0, 0.0, 20.0]]))
    assert np.median(top) == pytest.approx(r20, abs=0.5)  # the part spans x, rows shift with x
    sens = abs(np.median(belt) - np.median(top)) / 20.0
    assert sens == pytest.approx(doc["sensitivity_px_per_mm"], rel=0.1)


def test_cli_design_broken_mesh_is_one_line(tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal nan nan nan\nendsolid\n" + b"\x00garbage" * 10)
    p = subprocess.run(
        [sys.executable, "-m", "bench.cli", "design", str(tmp_path / "d"), "--part", str(bad)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "broken.stl" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1

"""`laserbench design`: the figures come from the camera model, the designed scene renders them,
every sensor, laser and material figure is a scene parameter, and the part's misfits are warned."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bench.model.camera_model import CameraModel
from bench.pipeline.jobs.design import Datasheet, DesignError, DesignWarning, design
from tests.helpers.cli import laserbench_inprocess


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
    sheet = Datasheet(_part(tmp_path / "block.stl"), units="mm", angle_deg=30.0, standoff_mm=300.0)
    doc = design(sheet, tmp_path / "d")
    for name in ("block.xml", "block.py", "scene.xml", "scene.py", "design.json", "belt.ply", "part.ply"):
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
        design(Datasheet(part, "mm", angle_deg=0.0), tmp_path / "a")
    with pytest.raises(DesignError, match="outside the sensor's 480 rows"):
        design(Datasheet(part, "mm", range_mm=400.0, fov_mm=30.0), tmp_path / "b")
    with pytest.raises(DesignError, match="speckle_contrast"):
        design(Datasheet(part, "mm", speckle_contrast=2.0), tmp_path / "c")
    with pytest.raises(DesignError, match="--exposure"):
        design(Datasheet(part, "mm", exposure="fast"), tmp_path / "e")
    with pytest.raises(DesignError, match="--name"):
        design(Datasheet(part, "mm", name="../up"), tmp_path / "f")
    with pytest.raises(DesignError, match="Python module"):
        design(Datasheet(part, "mm", name="numpy"), tmp_path / "g")  # numpy.py would shadow numpy


def test_design_json_is_relative_poses_the_part_and_scales_speckle_with_contrast(tmp_path):
    """No absolute path; part_to_world maps the file's own vertices onto the scene's part.ply;
    the speckle limit is the Dorsch formula at the scene's contrast."""
    raw = trimesh.creation.box(extents=(2.0, 1.0, 0.5))  # inches, off-centre, below z = 0
    raw.apply_translation((3.0, -1.0, -2.0))
    raw.export(tmp_path / "block.stl")
    docs = {}
    for c in (0.1, 0.3):
        sheet = Datasheet(tmp_path / "block.stl", "inch", standoff_mm=250.0, fov_mm=100.0, speckle_contrast=c)
        docs[c] = design(sheet, tmp_path / f"d{c}")
    text = (tmp_path / "d0.1" / "design.json").read_text()
    assert str(tmp_path) not in text and json.loads(text)["part"]["file"] == "../block.stl"
    pose = np.asarray(docs[0.1]["part_to_world"])
    placed = trimesh.transform_points(raw.vertices, pose)
    scene_part = trimesh.load(tmp_path / "d0.1" / "part.ply")
    assert np.allclose(np.sort(placed, axis=0), np.sort(scene_part.vertices, axis=0), atol=1e-4)
    assert placed[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # on the belt
    assert placed[:, :2].min(axis=0) == pytest.approx(-placed[:, :2].max(axis=0))  # centred
    assert pose[0, 0] == pytest.approx(25.4)
    d = docs[0.1]
    sin_u = d["focal_length_mm"] / (2 * d["f_number"]) / 250.0
    want = 0.1 * 660e-6 / (2 * np.pi * sin_u * np.sin(np.radians(30.0)))
    assert d["speckle_depth_uncertainty_mm"] == pytest.approx(want, rel=1e-9)
    assert docs[0.3]["speckle_depth_uncertainty_mm"] == pytest.approx(3 * want, rel=1e-9)


def test_design_warns_naming_both_numbers(tmp_path):
    part = _part(tmp_path / "part.stl")  # 40 mm wide, 20 mm tall
    with pytest.warns(DesignWarning) as record:
        design(
            Datasheet(part, "mm", standoff_mm=200.0, fov_mm=30.0, range_mm=15.0, tilt_deg=0.0), tmp_path / "a"
        )
    messages = [str(w.message) for w in record]
    assert any("40 mm wide" in m and "30 mm field of view" in m for m in messages)
    assert any("20 mm tall" in m and "15 mm measuring range" in m for m in messages)
    assert any("depth of field" in m and "0..20 mm" in m for m in messages)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a part that fits (Scheimpflug tilt): no warning
        design(Datasheet(part, "mm", standoff_mm=200.0, fov_mm=100.0, range_mm=30.0), tmp_path / "b")


def test_cli_design_needs_units_and_warns_on_one_line(tmp_path):
    part = _part(tmp_path / "part.stl")
    rc, out, err = laserbench_inprocess("design", tmp_path / "d", "--part", part)
    assert rc == 2 and "--units" in err and len(err.strip().splitlines()) == 1
    rc, out, err = laserbench_inprocess(
        "design", tmp_path / "d", "--part", part, "--units", "mm", "--fov", "30", "--range", "30"
    )
    lines = err.strip().splitlines()
    assert rc == 0 and any(
        line.startswith("laserbench: warning: ") and "30 mm field of view" in line for line in lines
    )


def test_cli_design_broken_mesh_is_one_line(tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid x\nfacet normal nan nan nan\nendsolid\n" + b"\x00garbage" * 10)
    rc, _, err = laserbench_inprocess("design", tmp_path / "d", "--part", bad, "--units", "mm")
    assert rc == 2 and "broken.stl" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_designed_scene_is_named_and_declares_every_figure(variant, tmp_path):
    """The design's name names the scene (its results folder) through the scene.xml link; every
    declared parameter reaches the sensor, laser or material as loaded, in both forms."""
    from bench.render import param_check, scene

    sheet = Datasheet(_part(tmp_path / "part.stl"), "mm", standoff_mm=200.0, fov_mm=100.0, name="gauge")
    design(sheet, tmp_path / "d")
    overrides = {
        "f_number": 8.0,
        "laser_power": 0.02,
        "waist": 0.5,
        "speckle_contrast": 0.3,
        "tilt": 1.5,
        "bits": 10,
        "full_well_e": 20000.0,
        "read_noise_e": 7.0,
        "quantum_efficiency": 0.5,
    }
    for name in ("scene.xml", "scene.py"):
        source = scene.resolve(tmp_path / "d" / name)
        assert source.name == "gauge"
        declared = scene.scene_defaults(source)
        for key in (
            "exposure_time_us",
            "ambient_radiance",
            "gain_counts_per_e",
            "part_albedo",
            "part_roughness",
            "part_specular",
            "belt_albedo",
            "belt_roughness",
            "belt_specular",
            *overrides,
        ):
            assert key in declared, (name, key)
        typed = scene.parse_overrides(source, [f"{k}={v}" for k, v in overrides.items()])
        loaded = scene.load(source, spp=1, **typed)
        rendered = param_check.rendered_values(loaded)
        for key, value in overrides.items():
            assert rendered[key] == pytest.approx(value, rel=1e-6), (name, key)
        assert loaded.electronics["auto_exposure"] is True  # exposure_time_us = "auto"
        fixed = scene.load(source, spp=1, **scene.parse_overrides(source, ["exposure_time_us=80"]))
        assert not fixed.electronics["auto_exposure"] and fixed.electronics["exposure_time_us"] == 80.0
    with pytest.raises(scene.SceneError, match="exposure_time_us"):
        scene.load(scene.resolve(tmp_path / "d" / "scene.xml"), spp=1, exposure_time_us="fast")


def test_designed_scene_parameters_change_the_frame(variant, tmp_path):
    """--set f_number, part_albedo and exposure change what is rendered, as physics says."""
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene

    doc = design(
        Datasheet(_part(tmp_path / "part.stl"), "mm", standoff_mm=200.0, fov_mm=100.0), tmp_path / "d"
    )
    source = scene.resolve(tmp_path / "d" / "scene.xml")
    # Half the auto estimate: the line well below full scale, so nothing clips.
    exposure = f"{0.5 * doc['exposure_time_us']:.3f}"

    def frame(**params):
        return produce_frame(source, spp=2, params={"exposure_time_us": exposure, **params})

    base = frame()
    assert base.meta["exposure"] == {"mode": "fixed", "exposure_time_us": float(exposure)}
    assert base.frame.max() < base.meta["full_scale"]
    # At a fixed exposure the line's signal falls as 1/N^2 (f/4 -> f/8: a quarter) and with albedo.
    slow = frame(f_number=8.0)
    dark = frame(part_albedo=0.1)
    line = base.truth.state == "valid"
    top = line & (np.abs(base.truth.height_mm - 20.0) < 1e-3)

    def signal(f, mask):
        """Counts above each column's median within 5 rows of the true line (the ambient's
        quantised shot noise elsewhere in the column would bias a whole-column sum)."""
        cols, rows = base.truth.cols[mask], np.rint(base.truth.rows[mask]).astype(int)
        counts = f.frame.astype(float)
        near = np.stack([counts[np.clip(rows + k, 0, counts.shape[0] - 1), cols] for k in range(-5, 6)])
        return float(np.sum(near - np.median(counts[:, cols], axis=0)))

    assert signal(slow, line) == pytest.approx(signal(base, line) / 4, rel=0.25)
    assert signal(dark, top) < 0.4 * signal(base, top)

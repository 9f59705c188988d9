"""The user's own part: formats, units (never guessed), pose, and one-line errors for bad files."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from bench.render import user_mesh


def _box(path, extents, lift=True):
    b = trimesh.creation.box(extents=extents)
    if lift:
        b.apply_translation((0, 0, extents[2] / 2))
    b.export(path)
    return path


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb"])
def test_formats_trimesh_reads_load_in_mm(tmp_path, suffix):
    path = _box(tmp_path / f"part{suffix}", (40.0, 30.0, 20.0))
    part = user_mesh.load_part(path, units="mm")
    assert np.allclose(part.extents, (40.0, 30.0, 20.0))
    assert part.bounds[0, 2] == pytest.approx(0.0)


@pytest.mark.parametrize(("units", "scale"), [("mm", 1.0), ("cm", 0.1), ("m", 0.001), ("inch", 1 / 25.4)])
def test_units_scale_to_millimetres(tmp_path, units, scale):
    path = _box(tmp_path / "part.stl", (40.0 * scale, 30.0 * scale, 20.0 * scale))
    part = user_mesh.load_part(path, units=units)
    assert np.allclose(part.extents, (40.0, 30.0, 20.0), rtol=1e-6)


def test_unknown_units_and_implausible_size_are_said(tmp_path):
    path = _box(tmp_path / "part.stl", (0.04, 0.03, 0.02))
    with pytest.raises(user_mesh.MeshError, match="part.stl: unknown units 'feet'"):
        user_mesh.load_part(path, units="feet")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        user_mesh.load_part(path, units="mm")  # a 0.04 mm part: probably metres
    assert any(
        issubclass(w.category, user_mesh.UnitsWarning) and "part.stl" in str(w.message) for w in caught
    )


def test_pose_rotates_about_the_centre_and_sets_the_part_on_the_belt(tmp_path):
    path = _box(tmp_path / "part.stl", (40.0, 10.0, 10.0), lift=False)
    part = user_mesh.load_part(path, units="mm", position=(5.0, -7.0), rotate_deg=(0, 0, 90))
    assert np.allclose(part.extents, (10.0, 40.0, 10.0), atol=1e-9)
    assert np.allclose(part.bounds.mean(axis=0)[:2], (5.0, -7.0)) and part.bounds[0, 2] == pytest.approx(0.0)
    raised = user_mesh.load_part(path, units="mm", position=(0.0, 0.0, 3.0))
    assert raised.bounds[0, 2] == pytest.approx(3.0)


def test_broken_meshes_get_one_line_naming_the_file(tmp_path):
    garbage = tmp_path / "broken.stl"
    garbage.write_bytes(b"solid x\nfacet normal nan nan nan\nendsolid\n" + b"\x00garbage" * 10)
    with pytest.raises(user_mesh.MeshError, match="broken.stl") as exc:
        user_mesh.load_part(garbage, units="mm")
    assert "\n" not in str(exc.value)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(user_mesh.MeshError, match="nan.obj: 1 vertices are not finite"):
        user_mesh.load_part(nan, units="mm")
    open_mesh = tmp_path / "open.obj"
    open_mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    user_mesh.load_part(open_mesh, units="mm")  # an open sheet is fine for rendering
    with pytest.raises(user_mesh.MeshError, match="open.obj: the mesh is not watertight"):
        user_mesh.load_part(open_mesh, units="mm", watertight=True)
    with pytest.raises(user_mesh.MeshError, match="missing.stl: mesh file not found"):
        user_mesh.load_part(tmp_path / "missing.stl", units="mm")


def test_a_python_scene_with_a_user_part_renders_it_at_its_height(variant, tmp_path):
    """A posed STL in inches on the belt reads its true height in the truth, and rides in scans."""
    from bench.render import scene, truth

    _box(tmp_path / "part.stl", (1.0, 1.0, 0.5))  # inches
    (tmp_path / "userscene.py").write_text(
        """
from pathlib import Path
import math
import numpy as np
from bench.model.camera_model import look_at, scheimpflug_setup
from bench.render import geometry, scene_parts, user_mesh
HERE = Path(__file__).resolve().parent
DEFAULTS = {"spp": 4, "seed": 0, "exposure_time_us": 800.0, "speckle_contrast": 0.0, "f_number": 4.0}
def scene(**params):
    p = {**DEFAULTS, **params}
    eye = np.array([0.0, -300 * math.sin(0.4), 300 * math.cos(0.4)])
    cam = look_at(eye, (0, 0, 0), (0, 0, 1))
    laser = np.eye(4)
    laser[:3, 0], laser[:3, 1], laser[:3, 2], laser[:3, 3] = (-1, 0, 0), (0, 1, 0), (0, 0, -1), (0, 0, 350)
    focus, tilt = scheimpflug_setup(cam, 12.0, laser[:3, 3], laser[:3, 1])
    part = user_mesh.load_part(HERE / "part.stl", units="inch", rotate_deg=(0, 0, 30))
    return {"type": "scene", "integrator": {"type": "laser_split"},
            "sensor": scene_parts.scheimpflug_sensor(
                cam, focal_length=12.0, focus_distance=focus, tilt=tilt, params=p),
            "laser": scene_parts.laser_sheet(
                laser, power=0.01, fan_angle=30.0, waist=0.5, waist_distance=350.0),
            "ambient": scene_parts.constant_ambient(5e-7),
            "belt": scene_parts.mitsuba_mesh("belt", geometry.belt(), user_mesh.material("matte")),
            "part": scene_parts.mitsuba_mesh("part", part, user_mesh.material("aluminium"))}
"""
    )
    loaded = scene.load(scene.resolve(tmp_path / "userscene.py"))
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    heights = t.height_mm[t.state == "valid"]
    assert np.sum(np.abs(heights - 12.7) < 1e-3) > 20 and np.sum(np.abs(heights) < 1e-3) > 20


def test_an_xml_scene_takes_a_user_mesh_with_units_and_pose(variant, tmp_path):
    """``<shape type="usermesh">`` in XML: an STL in inches, turned, reads its true height."""
    import re

    from bench.render import scene, truth
    from tests.helpers.paths import ROOT

    _box(tmp_path / "part.stl", (1.0, 1.0, 0.5))  # inches
    doc = (ROOT / "docs" / "scenes.md").read_text()
    xml = re.search(r"<!-- file: bracket.xml -->\n```xml\n(.*?)```", doc, flags=re.S).group(1)
    shape = """<shape type="usermesh" id="part">
        <string name="filename" value="part.stl"/>
        <string name="units" value="inch"/>
        <vector name="position" x="5" y="0"/>
        <vector name="rotate_deg" x="0" y="0" z="30"/>
        <bsdf type="diffuse"><spectrum name="reflectance" value="0.5"/></bsdf>
    </shape>
</scene>"""
    xml = re.sub(r'<shape type="ply" id="bracket">.*?</shape>\s*</scene>', shape, xml, flags=re.S)
    (tmp_path / "usermesh.xml").write_text(xml)
    loaded = scene.load(scene.resolve(tmp_path / "usermesh.xml"))
    t = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    heights = t.height_mm[t.state == "valid"]
    assert np.sum(np.abs(heights - 12.7) < 1e-3) > 20
    (tmp_path / "nounits.xml").write_text(xml.replace('<string name="units" value="inch"/>', ""))
    with pytest.raises(user_mesh.MeshError, match="needs"):
        scene.load(scene.resolve(tmp_path / "nounits.xml"))

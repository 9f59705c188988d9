"""Every built-in scene that ships as XML and as Python: the two are the same scene.

The Python scene is the source (its rig is ``bench.render.rigs``); the XML twin writes the same
numbers literally, so these tests catch a drift either way:

- the same description once loaded: declared parameters and their defaults, camera and laser
  (pose, optics, film, electronics), ambient light, integrator and its properties, and every shape
  (id, material, vertices, faces); cheap, for all twins;
- the same ground truth (valid columns equal, rows within 1e-4 px, same per-column states) and the
  same noise-free laser radiance at 4 spp with the same seed (relative L1 < 1e-3; the XML's
  matrices carry 12 significant digits, its meshes are the Python meshes exported as float PLY).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.render import radiance as render
from bench.render import scene, truth
from tests.helpers.paths import SCENES

#: The built-in scenes written both ways (scan_target is Python only).
TWINS = [
    "profile_target",
    "profile_target_untilted",
    "calibration_steps",
    "ghost_corner",
    "electrode_burr",
    "translucent_block",
]


def _close(a, b, *, abs_tol: float) -> bool:
    return np.shape(a) == np.shape(b) and bool(np.allclose(a, b, rtol=1e-9, atol=abs_tol))


def _declared_differences(xml, py) -> list[str]:
    """Declared parameters: the same names in the same order, the same defaults. A Python default
    of None is derived by the scene (profile_target's tilt): the XML must write the derived value."""
    xml_defaults = scene.scene_defaults(xml.source)
    py_defaults = scene.scene_defaults(py.source)
    if list(xml_defaults) != list(py_defaults):
        return [f"declared parameters: XML {list(xml_defaults)} vs Python {list(py_defaults)}"]
    derived = {"tilt": py.camera.tilt_deg}
    out = []
    for name, text in xml_defaults.items():
        want = derived[name] if py_defaults[name] is None else py_defaults[name]
        if not math.isclose(float(text), float(want), rel_tol=1e-9, abs_tol=1e-9):
            out.append(f"default {name}: XML {text} vs Python {want!r}")
    return out


def _rig_differences(xml, py) -> list[str]:
    """Camera model, film, sampler, sensor electronics, lasers, the other emitters."""
    out = []
    a, b = xml.camera, py.camera
    # The sensor keeps its pose in float32: the XML's 12 digits and the exact pose round alike.
    if not _close(a.to_world, b.to_world, abs_tol=1e-5):
        out.append(f"camera to_world:\n{a.to_world}\nvs\n{b.to_world}")
    for field in (
        "focal_length",
        "f_number",
        "focus_distance",
        "tilt_deg",
        "pixel_pitch_um",
        "width",
        "height",
    ):
        if not math.isclose(getattr(a, field), getattr(b, field), rel_tol=1e-9, abs_tol=1e-9):
            out.append(f"camera {field}: XML {getattr(a, field)} vs Python {getattr(b, field)}")
    sa, sb = xml.scene.sensors()[0], py.scene.sensors()[0]
    for what, ta, tb in (
        ("film", str(sa.film()), str(sb.film())),
        ("sampler", str(sa.sampler()), str(sb.sampler())),
        ("electronics", xml.electronics, py.electronics),
    ):
        if ta != tb:
            out.append(f"{what}: XML {ta} vs Python {tb}")
    if len(xml.lasers) != len(py.lasers):
        return [*out, f"lasers: XML {len(xml.lasers)} vs Python {len(py.lasers)}"]
    for la, lb in zip(xml.lasers, py.lasers, strict=True):
        for key in la.keys() | lb.keys():
            if not _close(la.get(key), lb.get(key), abs_tol=1e-8):
                out.append(f"laser {key}: XML {la.get(key)} vs Python {lb.get(key)}")
    others = [
        sorted(str(e) for e in loaded.scene.emitters() if type(e).__name__ != "LaserSheet")
        for loaded in (xml, py)
    ]
    if others[0] != others[1]:
        out.append(f"other emitters: XML {others[0]} vs Python {others[1]}")
    return out


def _integrator_and_shape_differences(xml, py) -> list[str]:
    """Integrator type and properties; shape ids in order, materials, normals, vertices, faces."""
    import mitsuba as mi

    out = []
    ia, ib = xml.scene.integrator(), py.scene.integrator()
    if type(ia).__name__ != type(ib).__name__ or ia.property_values() != ib.property_values():
        out.append(
            f"integrator: XML {type(ia).__name__} {ia.property_values()} vs Python {ib.property_values()}"
        )
    shapes_a = {s.id(): s for s in xml.scene.shapes()}
    shapes_b = {s.id(): s for s in py.scene.shapes()}
    if list(shapes_a) != list(shapes_b):
        return [*out, f"shapes: XML {list(shapes_a)} vs Python {list(shapes_b)}"]
    for name, sa in shapes_a.items():
        sb = shapes_b[name]
        if str(sa.bsdf()) != str(sb.bsdf()):
            out.append(f"shape {name} material: XML {sa.bsdf()} vs Python {sb.bsdf()}")
        if sa.has_vertex_normals() != sb.has_vertex_normals():
            out.append(f"shape {name}: vertex normals XML {sa.has_vertex_normals()} vs Python")
        pa, pb = mi.traverse(sa), mi.traverse(sb)
        if not np.array_equal(np.array(pa["faces"]), np.array(pb["faces"])):
            out.append(f"shape {name}: faces differ (run the scene's write_meshes()?)")
        elif not _close(np.array(pa["vertex_positions"]), np.array(pb["vertex_positions"]), abs_tol=1e-5):
            out.append(f"shape {name}: vertices differ (run the scene's write_meshes()?)")
    return out


def _twin_differences(xml_path, py_path) -> list[str]:
    """What differs between an XML scene and its Python twin, once loaded (empty: the same scene)."""
    xml = scene.load(scene.resolve(xml_path), spp=1)
    py = scene.load(scene.resolve(py_path), spp=1)
    return [
        *_declared_differences(xml, py),
        *_rig_differences(xml, py),
        *_integrator_and_shape_differences(xml, py),
    ]


@pytest.mark.parametrize("name", TWINS)
def test_xml_twin_describes_the_python_scene(variant, name):
    assert not _twin_differences(SCENES / f"{name}.xml", SCENES / f"{name}.py")


@pytest.mark.parametrize(
    ("old", "new", "caught"),
    [
        ('name="exposure_time_us" value="1102"', 'name="exposure_time_us" value="1100"', "default exposure"),
        ('name="tilt" value="3.22135832999"', 'name="tilt" value="3.2"', "default tilt"),
        ('<float name="fan_angle" value="60"/>', '<float name="fan_angle" value="61"/>', "laser fan_angle"),
        ("0.207911690818 -115 ", "0.207911690818 -114 ", "laser to_world"),
        (
            '<float name="focal_length" value="8"/>',
            '<float name="focal_length" value="8.5"/>',
            "focal_length",
        ),
        ('<integer name="width" value="640"/>', '<integer name="width" value="600"/>', "camera width"),
        ('<float name="read_noise_e" value="5"/>', '<float name="read_noise_e" value="6"/>', "electronics"),
        ('<float name="alpha" value="0.15"/>', '<float name="alpha" value="0.2"/>', "prism material"),
        ('<integer name="max_depth" value="1"/>', '<integer name="max_depth" value="2"/>', "integrator"),
        ("meshes/profile_target_bump.ply", "meshes/profile_target_prism.ply", "shape bump"),
    ],
)
def test_the_twin_check_catches_a_drift_of_the_xml(variant, tmp_path, old, new, caught):
    """Each edit of profile_target.xml alone (the Python twin unchanged) is reported."""
    assert any(caught in line for line in _edited_twin(tmp_path, "xml", old, new)), caught


@pytest.mark.parametrize(
    ("old", "new", "caught"),
    [
        ('"weight": 0.3,', '"weight": 0.35,', "prism material"),
        ('"x_center": -70.0, "height": 30.0', '"x_center": -70.0, "height": 31.0', "shape bump: vertices"),
        ('"tilt": None}', '"tilt": None, "f_number": 5.6}', "default f_number"),
    ],
)
def test_the_twin_check_catches_a_drift_of_the_python(variant, tmp_path, old, new, caught):
    """Each edit of profile_target.py alone (the XML twin unchanged) is reported."""
    assert any(caught in line for line in _edited_twin(tmp_path, "py", old, new)), caught


def _edited_twin(tmp_path, which: str, old: str, new: str) -> list[str]:
    """The differences after replacing ``old`` by ``new`` in a copy of profile_target.<which>."""
    (tmp_path / "meshes").symlink_to(SCENES / "meshes")
    for ext in ("xml", "py"):
        text = (SCENES / f"profile_target.{ext}").read_text()
        if ext == which:
            assert old in text
            text = text.replace(old, new)
        (tmp_path / f"profile_target.{ext}").write_text(text)
    return _twin_differences(tmp_path / "profile_target.xml", tmp_path / "profile_target.py")


def _truth(loaded):
    return truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])


def _assert_same_truth(a, b):
    ka, kb = a.state == "valid", b.state == "valid"
    assert ka.sum() > 100
    assert np.array_equal(a.cols[ka], b.cols[kb])
    assert np.max(np.abs(a.rows[ka] - b.rows[kb])) < 1e-4
    assert np.array_equal(a.state, b.state)


def _pair(name: str, **overrides):
    xml = scene.load(scene.resolve(SCENES / f"{name}.xml"), **overrides)
    py = scene.load(scene.resolve(SCENES / f"{name}.py"), **overrides)
    return xml, py


@pytest.mark.parametrize(
    "name", ["profile_target_untilted", "calibration_steps", "ghost_corner", "electrode_burr"]
)
def test_xml_and_python_give_the_same_truth_and_radiance(variant, name):
    xml, py = _pair(name, spp=4, seed=3)
    assert xml.params.keys() == py.params.keys()
    assert xml.max_depth == py.max_depth
    assert xml.camera.tilt_deg == pytest.approx(py.camera.tilt_deg, abs=1e-9)
    _assert_same_truth(_truth(xml), _truth(py))
    laser_xml, _, _ = render.render_radiance(xml)
    laser_py, _, _ = render.render_radiance(py)
    assert laser_xml.sum() > 0
    rel = np.abs(laser_xml.astype(np.float64) - laser_py).sum() / laser_py.astype(np.float64).sum()
    assert rel < 1e-3


def test_xml_parameters_reach_the_electrode_foil(variant):
    """specular_weight scales the copper lobe in the XML as in the Python scene."""
    xml, py = _pair("electrode_burr", spp=1, specular_weight=0.1)
    laser_xml, _, _ = render.render_radiance(xml)
    laser_py, _, _ = render.render_radiance(py)
    rel = np.abs(laser_xml.astype(np.float64) - laser_py).sum() / laser_py.astype(np.float64).sum()
    assert rel < 1e-3


def test_translucent_block_xml_and_python_give_the_same_truth_and_radiance(variant):
    """The XML loads the laser_subsurface plugin; radiance compared on a short walk (1 spp, 4 events)."""
    xml, py = _pair("translucent_block", spp=1)
    for loaded in (xml, py):
        assert type(loaded.scene.integrator()).__name__ == "LaserSubsurfaceIntegrator"
    assert xml.params.keys() == py.params.keys()
    assert xml.max_depth == py.max_depth == 32
    _assert_same_truth(_truth(xml), _truth(py))
    xml, py = _pair("translucent_block", spp=1, max_depth=4)
    laser_xml, _, _ = render.render_radiance(xml)
    laser_py, _, _ = render.render_radiance(py)
    assert laser_xml.sum() > 0
    rel = np.abs(laser_xml.astype(np.float64) - laser_py).sum() / laser_py.astype(np.float64).sum()
    assert rel < 1e-3


def test_xml_calibration_target_comes_from_the_python_scene_beside_it(variant, tmp_path):
    from bench.pipeline.jobs.calibrate import CalibrationError, target_treads

    treads = target_treads(scene.resolve("calibration_steps"))
    assert scene.resolve("calibration_steps").kind == "xml"
    assert treads.shape == (7, 3) and set(treads[:, 2]) == {0.0, 5.0, 10.0, 20.0, 30.0, 40.0}
    alone = tmp_path / "calibration_steps.xml"
    alone.write_text((SCENES / "calibration_steps.xml").read_text())
    with pytest.raises(CalibrationError, match="CALIBRATION_TARGET in calibration_steps.py"):
        target_treads(scene.resolve(alone))

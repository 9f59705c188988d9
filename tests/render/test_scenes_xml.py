"""Every extractor-breaking scene ships as XML and as Python: the two are the same scene.

Same ground truth (valid columns equal, rows within 1e-4 px, same per-column states) and the same
noise-free laser radiance at 4 spp with the same seed (relative L1 < 1e-3; the XML's matrices
carry 12 significant digits, its meshes are the Python meshes exported as float PLY).
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.render import radiance as render
from bench.render import scene, truth
from tests.helpers.paths import SCENES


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

"""Numerical extremes of the sensor model and ground truth on degenerate geometry.

Sensor (``bench.model.sensor``): exposure 0 and non-finite are clear ValueErrors naming the parameter;
huge exposures saturate instead of overflowing; only 8/10/12/16 bits exist; zero read noise is
exact. A Hypothesis property covers the valid settings space.

Truth (``bench.render.truth.compute_truth``) on small Mitsuba scenes: a facet lying in the laser plane,
grazing incidence, a sheet containing the scan direction, the camera inside the laser plane, and
a laser out of view. No crash, no silent garbage; where the bench still gives garbage or dies the
test is a strict xfail naming the defect (reported to the lead, files not owned by this suite).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.model import sensor
from bench.model.sensor import SensorSettings
from tests.stress.geometry_cases import H, W, tiny_scene, tiny_truth

ROOT = Path(__file__).resolve().parents[2]

# ------------------------------------------------------------------------------------- sensor


@pytest.mark.parametrize("value", [0, 0.0, -1.0, math.nan, math.inf])
def test_exposure_must_be_positive_and_finite(value):
    with pytest.raises(ValueError, match="exposure_time_us"):
        SensorSettings(exposure_time_us=value)


@pytest.mark.parametrize("bits", range(0, 18))
def test_only_supported_bit_depths(bits):
    if bits in (8, 10, 12, 16):
        s = SensorSettings(bits=bits, read_noise_e=0.0)
        assert sensor.full_scale(s) == 2**bits - 1
        frame = sensor.apply_electrons(np.full((3, 3), 1e9), 0.0, s, seed=0)
        assert frame.dtype == (np.uint8 if bits == 8 else np.uint16)
        assert np.all(frame == 2**bits - 1)  # the well clips, gain maps full well to full scale
    else:
        with pytest.raises(ValueError, match="bits must be one of"):
            SensorSettings(bits=bits)


def test_bool_bits_are_refused():
    with pytest.raises(ValueError, match="bits"):
        SensorSettings(bits=True)


def test_huge_exposure_saturates_to_full_scale():
    """1e15 us: the well clips; the frame reads full scale up to the read noise added after it."""
    s = SensorSettings(exposure_time_us=1e15, bits=16, read_noise_e=5.0)
    frame = sensor.expose(np.full((16, 16), 1e-6), 0.0, s, seed=1)
    gain = sensor.gain_counts_per_e(s)
    assert frame.dtype == np.uint16
    assert frame.min() >= 65535 - 6 * 5.0 * gain
    assert np.all(sensor.expected_counts(np.full((2, 2), 1e-6), 0.0, s) == 65535)


def test_absurd_exposure_saturates_instead_of_raising():
    s = SensorSettings(exposure_time_us=1e30, bits=16, read_noise_e=0.0)
    frame = sensor.expose(np.full((4, 4), 1e-6), 0.0, s, seed=1)
    assert np.all(frame == 65535)


def test_zero_read_noise_and_no_light_read_the_black_level_exactly():
    s = SensorSettings(read_noise_e=0.0, black_level_counts=12.0, bits=12)
    frame = sensor.expose(np.zeros((8, 8)), 0.0, s, seed=3)
    assert np.all(frame == 12)
    # Shot noise only: reproducible per seed, mean electrons recovered.
    light = np.full((64, 64), 2e-7)
    a, b = sensor.expose(light, 0.0, s, seed=5), sensor.expose(light, 0.0, s, seed=5)
    assert np.array_equal(a, b)
    k = sensor.electrons_per_radiance(s)
    mean_e = (a.astype(np.float64) - 12.0).mean() / sensor.gain_counts_per_e(s)
    assert mean_e == pytest.approx(2e-7 * k, rel=0.02)


def test_tiny_exposure_reads_black():
    s = SensorSettings(exposure_time_us=1e-30, read_noise_e=0.0, bits=16)
    assert np.all(sensor.expose(np.full((4, 4), 1e-6), 0.0, s, seed=0) == 0)


valid_settings = st.builds(
    SensorSettings,
    exposure_time_us=st.floats(1e-3, 1e9),
    quantum_efficiency=st.floats(0.01, 1.0),
    full_well_e=st.floats(10.0, 1e6),
    read_noise_e=st.floats(0.0, 100.0),
    bits=st.sampled_from([8, 10, 12, 16]),
    speckle_contrast=st.floats(0.0, 1.0),
    magnification=st.floats(0.0, 2.0),
)


def _check_exposure(s: SensorSettings, radiance: float, seed: int) -> None:
    laser = np.full((12, 10), radiance)
    laser[5] *= 10
    frame = sensor.expose(laser, radiance / 3, s, seed=seed)
    assert frame.shape == (12, 10)
    assert frame.dtype == (np.uint8 if s.bits == 8 else np.uint16)
    assert frame.max() <= sensor.full_scale(s)
    assert np.array_equal(frame, sensor.expose(laser, radiance / 3, s, seed=seed))
    expected = sensor.expected_counts(laser, radiance / 3, s)
    assert np.all(np.isfinite(expected)) and np.all((expected >= 0) & (expected <= sensor.full_scale(s)))


@settings(deadline=None)
@given(s=valid_settings, radiance=st.floats(0.0, 1e-3), seed=st.integers(0, 2**32 - 1))
def test_any_valid_settings_give_a_frame_in_range(s, radiance, seed):
    _check_exposure(s, radiance, seed)


@pytest.mark.stress
@settings(settings.get_profile("stress"), max_examples=2000)
@given(s=valid_settings, radiance=st.floats(0.0, 1e-3), seed=st.integers(0, 2**32 - 1))
def test_any_valid_settings_give_a_frame_in_range_stress(s, radiance, seed):
    _check_exposure(s, radiance, seed)


# -------------------------------------------------------------------------------------- truth


def _assert_sane(table):
    """Rows finite inside the image for every crossing; NaN only for columns with no crossing."""
    has_row = table.state != "no_target"
    assert np.all(np.isfinite(table.rows[has_row]))
    assert np.all((table.rows[has_row] >= -0.5) & (table.rows[has_row] <= H - 0.5))
    assert np.all(np.isnan(table.rows[~has_row]))
    assert set(table.cols) == set(range(W))


def _side_camera():
    return (0, -300, 500)


@pytest.fixture(scope="module")
def reference(variant):
    import mitsuba as mi

    cam, geometry, table = tiny_truth(mi, tiny_scene(mi, _side_camera(), (0, 0, 400), (0, 0, 0), (0, 1, 0)))
    return cam, geometry, table


def test_reference_geometry(reference):
    from bench.render import radiance as render

    cam, geometry, table = reference
    _assert_sane(table)
    assert np.all(table.state == "valid") and len(table.cols) == W
    calib = render.laser_plane_calibration(cam, geometry)
    assert np.max(np.abs(calib.height_mm(table.cols.astype(float), table.rows))) < 1e-3


def test_facet_lying_in_the_laser_plane(mi):
    """A box face coincides with the sheet: truth must not crash; the belt beside the box stays
    valid on the belt row and every reported crossing is finite and inside the image."""
    T = mi.ScalarTransform4f
    box = {
        "box": {
            "type": "cube",
            "to_world": T().translate([0, 50, 25]).scale([40, 50, 25]),
            "bsdf": {"type": "diffuse"},
        }
    }
    _, _, table = tiny_truth(mi, tiny_scene(mi, _side_camera(), (0, 0, 400), (0, 0, 0), (0, 1, 0), box))
    _assert_sane(table)
    valid = table.state == "valid"
    assert valid.any()
    belt = valid & (np.abs(table.height_mm) < 1e-6)
    assert np.all(np.abs(table.rows[belt] - 23.5) < 1e-3)


@pytest.mark.parametrize("deg", [60.0, 89.0, 89.9])
def test_grazing_incidence_keeps_the_belt_line(mi, reference, deg):
    """The sheet tilted towards the belt (89.9 deg: nearly parallel) still cuts the belt along
    the x axis: the same truth rows as the vertical sheet."""
    a = math.radians(deg)
    origin = (0, -400 * math.sin(a), 400 * math.cos(a))
    _, _, table = tiny_truth(
        mi, tiny_scene(mi, _side_camera(), origin, (0, 0, 0), (0, math.cos(a), math.sin(a)))
    )
    _assert_sane(table)
    assert np.all(table.state == "valid")
    np.testing.assert_allclose(table.rows, reference[2].rows, atol=1e-3)


def test_grazing_calibration_is_right_or_refused(mi, reference):
    from bench.render import radiance as render

    a = math.radians(89.9)
    origin = (0, -400 * math.sin(a), 400 * math.cos(a))
    cam, geometry, table = tiny_truth(
        mi, tiny_scene(mi, _side_camera(), origin, (0, 0, 0), (0, math.cos(a), math.sin(a)))
    )
    try:
        calib = render.laser_plane_calibration(cam, geometry)
    except ValueError:
        return
    assert np.max(np.abs(calib.height_mm(table.cols.astype(float), table.rows))) < 0.1


def test_sheet_containing_the_scan_direction(mi):
    """A sheet with normal along x images as a near-vertical line: truth finds few columns, stays
    sane, and calibration refuses with a clear error."""
    from bench.render import radiance as render

    cam, geometry, table = tiny_truth(mi, tiny_scene(mi, _side_camera(), (30, 0, 400), (30, 0, 0), (1, 0, 0)))
    _assert_sane(table)
    assert 0 < np.count_nonzero(table.state == "valid") <= 3
    with pytest.raises(ValueError, match="scan direction"):
        render.laser_plane_calibration(cam, geometry)


def test_camera_in_the_laser_plane_truth_is_sane(mi):
    _, _, table = tiny_truth(mi, tiny_scene(mi, (100, 0, 500), (0, 0, 400), (0, 0, 0), (0, 1, 0)))
    _assert_sane(table)


def test_camera_in_the_laser_plane_cannot_triangulate(mi):
    from bench.render import radiance as render

    cam, geometry, _ = tiny_truth(mi, tiny_scene(mi, (100, 0, 500), (0, 0, 400), (0, 0, 0), (0, 1, 0)))
    with pytest.raises(ValueError):
        render.laser_plane_calibration(cam, geometry)


OUT_OF_VIEW = """
import json, sys
import numpy as np
sys.path.insert(0, {root!r})
from bench.render.mitsuba_env import ensure_variant
ensure_variant("llvm_ad_mono")
import mitsuba as mi
import tests.conftest  # registers the Hypothesis profiles this module uses at import
from tests.stress.geometry_cases import tiny_scene, tiny_truth
_, _, table = tiny_truth(mi, tiny_scene(mi, (0, -300, 500), (0, 2000, 400), (0, 2000, 0), (0, 1, 0)))
print(json.dumps(sorted(set(table.state.tolist()))))
"""


def test_laser_out_of_view_gives_no_target(tmp_path):
    """Run in a child process: an empty ray batch once aborted the whole process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", OUT_OF_VIEW.format(root=str(ROOT))],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-500:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == ["no_target"]

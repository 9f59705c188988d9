"""Tests of the analytic textbook frame (scenes.textbook_profile)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.fileio import read_exr, read_png
from bench.model.calibration import Calibration
from bench.model.sensor import electrons_per_radiance
from bench.model.truthtable import TruthTable
from scenes import textbook_profile as tp


@pytest.fixture(scope="module")
def clean():
    return tp.render(0, noise=False)


@pytest.fixture(scope="module")
def noisy():
    return tp.render(3)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of each run of True."""
    padded = np.concatenate(([0], mask.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_module_marker_and_no_mitsuba_on_warm_path():
    assert tp.SCENE_KIND == "analytic"
    code = (
        "import sys, bench.model.sensor, bench.fileio, bench.metrics.score, bench.model.truthtable; "
        "import scenes.textbook_profile as t; "
        "t.render(0); print(sorted(m for m in sys.modules if m.split('.')[0] in ('mitsuba', 'drjit')))"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_truth_follows_geometry(clean):
    t = clean.truth
    assert t.width == 640 and clean.frame.shape == (480, 640) and clean.frame.dtype == np.uint8
    cols = np.arange(640)
    np.testing.assert_allclose(t.height_mm, (360 - t.rows) / 0.8, atol=1e-12)
    np.testing.assert_allclose(clean.calibration.height_mm(cols, t.rows), t.height_mm, atol=1e-9)
    assert isinstance(clean.calibration, Calibration)
    # belt, prism apex, bump top
    assert t.rows[0] == 360.0 and t.rows[100] == 360.0 and t.rows[600] == 360.0
    assert t.height_mm[220] == pytest.approx(50.0) and t.rows[220] == pytest.approx(320.0)
    assert t.height_mm[460] == pytest.approx(30.0) and t.rows[460] == pytest.approx(336.0)
    assert t.height_mm.max() == pytest.approx(50.0)
    # prism is linear (triangular), bump is a circle of radius (100^2 + 30^2) / 60 mm
    np.testing.assert_allclose(np.diff(t.height_mm[140:221], 2), 0.0, atol=1e-9)
    radius = (100.0**2 + 30.0**2) / 60.0
    x = (cols[380:541] - 460) * 1.25
    np.testing.assert_allclose(t.height_mm[380:541], np.sqrt(radius**2 - x**2) - (radius - 30.0), atol=1e-9)


def test_saturated_run_and_shadow_gap(clean):
    t = clean.truth
    sat_runs = runs(t.saturated)
    assert len(sat_runs) == 1
    start, length = sat_runs[0]
    assert 40 <= length <= 60 and start < 220 < start + length  # at the prism apex
    shadow_runs = runs(t.state == "laser_shadow")
    assert len(shadow_runs) == 1
    start, length = shadow_runs[0]
    assert 30 <= length <= 45 and 220 < start and start + length <= 300  # right slope
    assert set(np.unique(t.state)) == {"valid", "laser_shadow"}
    # the plateau really clips: several rows at 255 in each saturated column
    sat_cols = np.flatnonzero(t.saturated)
    assert ((clean.frame[:, sat_cols] == 255).sum(axis=0) >= 3).all()
    # and no line in the shadow: the columns are flat background
    shadow_cols = np.flatnonzero(t.state == "laser_shadow")
    assert (clean.frame[:, shadow_cols] == 30).all()
    # segments: normal elsewhere
    masks = t.segment_masks()
    assert masks["normal"].sum() == 640 - len(sat_cols) - len(shadow_cols)


def test_noise_free_levels(clean):
    belt = np.r_[0:140, 300:380, 541:640]
    f = clean.frame.astype(np.float64)
    assert f[360, belt].mean() == pytest.approx(220.0, abs=3.0)  # pixel-integrated peak ~1 % low
    assert np.median(f[:300, belt]) == 30.0 and np.median(f[400:, belt]) == 30.0
    # line centred on the true row: pixel-integrated Gaussian centroid is unbiased
    line = clean.expected - 30.0
    r = np.arange(480)[:, None]
    normal = clean.truth.segment_masks()["normal"]
    centroid = (line * r).sum(axis=0)[normal] / line.sum(axis=0)[normal]
    np.testing.assert_allclose(centroid, clean.truth.rows[normal], atol=1e-6)


def test_noise_and_speckle_present(clean, noisy):
    diff = noisy.frame.astype(np.float64) - clean.frame
    assert 0.5 < diff[:300, :].std() < 3.0  # background shot + read noise, a count or so
    belt = np.r_[0:140, 300:380, 541:640]
    peak = noisy.frame[360, belt].astype(np.float64)
    assert peak.std() > 8.0  # speckle (contrast 0.1 of ~190) plus shot noise


def test_seeds_reproducible():
    a = tp.render(5)
    np.testing.assert_array_equal(a.frame, tp.render(5).frame)
    assert not np.array_equal(a.frame, tp.render(6).frame)
    assert a.meta["seed"] == 5


def test_parameters_and_validation():
    f = tp.render(0, peak=130.0, background=10.0, sigma_px=3.0, noise=False)
    assert f.frame[360, 50] == pytest.approx(130, abs=2)
    assert f.frame[100, 50] == 10
    with pytest.raises(ValueError, match="sigma_px"):
        tp.render(0, sigma_px=0.0)
    with pytest.raises(ValueError, match="peak"):
        tp.render(0, peak=20.0)
    with pytest.raises(ValueError, match="seed"):
        tp.render(-1)


def test_write_outputs(tmp_path, noisy):
    paths = tp.write_outputs(noisy, tmp_path / "out")
    assert sorted(p.name for p in paths.values()) == sorted(
        ["frame.png", "truth.csv", "calibration.json", "meta.json", "radiance.exr"]
    )
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == sorted(paths)  # no temp files left
    np.testing.assert_array_equal(read_png(out / "frame.png"), noisy.frame)
    truth = TruthTable.read(out / "truth.csv")
    np.testing.assert_array_equal(truth.rows, noisy.truth.rows)
    np.testing.assert_array_equal(truth.saturated, noisy.truth.saturated)
    cal = Calibration.load(out / "calibration.json")
    np.testing.assert_allclose(cal.H, noisy.calibration.H)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scene"] == "textbook_profile" and meta["seed"] == 3 and meta["generator_version"]
    exr = read_exr(out / "radiance.exr")
    assert set(exr) == {"laser", "ambient"} and exr["laser"].dtype == np.float32
    k = electrons_per_radiance(noisy.settings)
    np.testing.assert_allclose(exr["laser"] * k, noisy.laser_e, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(exr["ambient"] * k, noisy.ambient_e, rtol=1e-6)

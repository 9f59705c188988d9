"""A predicted sigma for every scanned point that the measured errors honour: on flat pixels of a
rendered scan, |error| <= 2 sigma on 85-99 % of pixels."""

from __future__ import annotations

import numpy as np
import pytest

from bench.metrics import point_cloud, point_sigma
from bench.metrics.rangeimage import read_heights_exr
from bench.pipeline.jobs.scan import run_scan, write_scan
from bench.render import scene
from tests.helpers.shared import build_once


def _within_2sigma(result):
    z, t, s = result.range_image.heights_mm, result.truth_rectified, result.sigma_rectified
    m = np.isfinite(z) & np.isfinite(t) & np.isfinite(s) & point_sigma.flat_pixels(t)
    return float(np.mean(np.abs(z - t)[m] <= 2 * s[m])), int(m.sum())


@pytest.fixture(scope="module")
def target_scan(variant, tmp_path_factory):
    """``(ScanResult, its output folder)``: 8 frames of scan_target, scanned once per test run
    (whichever xdist worker asks first); the tests only read them."""

    def build(folder):
        source = scene.resolve("scan_target")
        result = run_scan(source, frames=8, step_mm=1.0, extractor="gaussian", spp=4, cache_root=folder / "c")
        out = folder / "scan"
        write_scan(result, out, source=source, extractor="gaussian", step_mm=1.0)
        return result, out

    return build_once(tmp_path_factory, "scan-sigma-target", build)


def test_sigma_holds_on_flat_pixels_of_scan_target(target_scan):
    result, _ = target_scan
    frac, n = _within_2sigma(result)
    assert n > 300
    assert 0.85 <= frac <= 0.99, frac
    assert result.scores["uncertainty"]["within_2sigma"] == pytest.approx(frac)


def test_sigma_is_written_beside_the_range_image_and_in_the_cloud(target_scan):
    result, out = target_scan
    sigma = read_heights_exr(out / "range_sigma.exr")
    assert sigma.shape == result.range_image.heights_mm.shape
    # A cell with a sigma holds a point; flagged points hold none.
    assert not (np.isfinite(sigma) & ~np.isfinite(result.range_image.heights_mm)).any()
    cloud = point_cloud.read_ply(out / "cloud.ply")
    assert "sigma_mm" in cloud and np.isfinite(cloud["sigma_mm"]).mean() > 0.5
    header = (out / "cloud.csv").read_text().splitlines()[0]
    assert header.endswith(",sigma_mm")
    flagged = result.scores["uncertainty"]["flagged"]
    assert flagged["edge"] > 0 and flagged["no_efficiency"] == 0


@pytest.mark.slow
def test_sigma_holds_on_a_designed_part_of_boxes(variant, tmp_path):
    import trimesh

    def box(x0, x1, y0, y1, z0, z1):
        b = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
        b.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
        return b

    part = trimesh.util.concatenate([box(-40, 40, -25, 25, 0, 12), box(10, 40, -25, 25, 12, 20)])
    stl = tmp_path / "plate.stl"
    part.export(stl)
    from tests.helpers.cli import laserbench

    d = tmp_path / "design"
    rc, _, err = laserbench(
        "design",
        str(d),
        "--part",
        str(stl),
        "--units",
        "mm",
        "--angle",
        "30",
        "--standoff",
        "200",
        "--range",
        "40",
        "--fov",
        "120",
        "--name",
        "plate",
    )
    assert rc == 0, err
    result = run_scan(
        scene.resolve(str(d / "scene.xml")),
        frames=40,
        step_mm=1.0,
        extractor="gaussian",
        spp=4,
        cache_root=tmp_path / "cache",
    )
    frac, n = _within_2sigma(result)
    assert n > 500
    assert 0.85 <= frac <= 0.99, frac

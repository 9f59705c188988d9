"""Per-point sigma: the line model read from a frame, sensitivity, flags, quantisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.metrics import point_sigma
from bench.model import line_frames, sensor


def test_line_model_reads_peak_width_and_background_from_the_frame():
    centre = line_frames.phases(41, 20.0)
    img = line_frames.gaussian_line(centre, 1.5, height=48, amplitude=100.0, background=12.0)
    m = point_sigma.frame_line_model(img, centre)
    assert np.allclose(m["background"], 12.0)
    assert np.allclose(m["width"], 1.5, atol=0.15)  # moment estimate (no extractor width)
    g0 = math.sqrt(2 * math.pi) * 1.5 * math.erf(0.5 / (1.5 * math.sqrt(2)))
    assert np.all(m["peak"] <= 100.0 + 1e-9) and np.all(m["peak"] >= 100.0 * g0 * 0.8)
    assert not m["flags"].any()


def test_a_second_line_in_the_column_is_flagged():
    centre = np.full(8, 10.0)
    img = line_frames.gaussian_line(centre, 1.0, height=48, amplitude=100.0)
    img += line_frames.gaussian_line(np.full(8, 35.0), 1.0, height=48, amplitude=60.0)
    flags = point_sigma.frame_line_model(img, centre)["flags"]
    assert np.all(flags & point_sigma.FLAGS["interreflection"])


def test_sensitivity_of_a_linear_calibration():
    class Linear:
        def height_mm(self, cols, rows):
            return -np.asarray(rows) / 4.0  # 4 px per mm

    s = point_sigma.sensitivity_px_per_mm(Linear(), np.arange(3.0), np.array([10.0, 20.0, 30.0]))
    assert np.allclose(s, 4.0)


def test_sigma_adds_quantisation_and_flags_clipped_lines():
    settings = sensor.SensorSettings()
    sigma, flags = point_sigma.point_sigma_mm(
        np.array([100.0, 260.0]), 1.2, 5.0, settings, 3.0, efficiency=1.3, resolution_z_mm=1 / 64
    )
    assert sigma[0] > point_sigma.quantisation_mm(1 / 64) and math.isnan(sigma[1])
    assert point_sigma.flag_names(flags[1]) == ["saturated"]
    nan_eta, flags = point_sigma.point_sigma_mm(
        100.0, 1.2, 5.0, settings, 3.0, efficiency=math.nan, resolution_z_mm=0
    )
    assert math.isnan(float(nan_eta)) and point_sigma.flag_names(int(flags)) == ["no_efficiency"]


def test_edges_are_flagged_but_slopes_are_not():
    z = np.tile(np.arange(10.0) * 2.0, (5, 1))  # a 2 mm/column slope
    assert not point_sigma.edge_flags(z).any()
    z[:, 6:] += 3.0  # a 3 mm step between columns 5 and 6
    assert point_sigma.edge_flags(z)[:, 5:7].all() and not point_sigma.edge_flags(z)[:, :4].any()


def test_calibration_table_bins_by_sigma():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.01, 0.1, 20000)
    e = rng.normal(0.0, s)
    table = point_sigma.calibration_table(e, s, bins=4)
    assert len(table) == 4 and sum(b["n"] for b in table) == 20000
    for b in table:
        assert b["within_2sigma"] == pytest.approx(0.9545, abs=0.02)


def test_background_median_equals_nanmedian():
    # The sort-based median against np.nanmedian of the masked image, value for value: odd and
    # even counts, NaN and inf pixels, a line at the border, columns without a line, a column
    # whose every pixel is NaN outside the line (NaN), and one whose whole column is the line.
    rng = np.random.default_rng(9)
    h, w = 40, 300
    img = rng.integers(0, 255, (h, w)).astype(np.float64) + rng.choice([0.0, 0.25, 0.5], (h, w))
    img[rng.random((h, w)) < 0.05] = np.nan
    img[rng.random((h, w)) < 0.02] = np.inf
    rows = rng.uniform(-2, h + 2, w)
    rows[::9] = np.nan
    width = rng.uniform(0.3, 3.0, w)
    width[5] = 30.0  # the guard covers the whole column: the column's plain median
    img[:, 6] = np.nan
    rows[6], width[6] = 20.0, 1.0
    got = point_sigma.column_background(img, rows, width)
    guard = np.maximum(3.0, point_sigma.BACKGROUND_GUARD_WIDTHS * width)
    near = np.abs(np.arange(h)[:, None] - rows[None, :]) <= guard[None, :]
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # the all-NaN column
            expected = np.nanmedian(np.where(near, np.nan, img), axis=0)
    expected[5] = np.median(img[:, 5])
    assert np.isnan(got[6]) and np.isfinite(got[1])
    np.testing.assert_array_equal(got, expected)

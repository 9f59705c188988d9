"""Common semantics of every built-in: threshold, ROI, output range, bad input, parameters."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line
from extractors import registry
from extractors.base import ExtractorInputError, LineResult

BUILTINS = registry.builtin_names()


def line_with_gap(noise: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """uint8 (120, 60): line in columns 0-19 and 40-59, pure background (30 counts + noise) in 20-39."""
    rng = np.random.default_rng(seed)
    centre = 60.0 + 0.1 * np.arange(60)
    image = gaussian_line(centre, 2.0, height=120, amplitude=180.0, background=30.0)
    gap = np.zeros(60, dtype=bool)
    gap[20:40] = True
    image[:, gap] = 30.0
    image = image + rng.normal(0.0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8), centre, gap


@pytest.mark.parametrize("name", BUILTINS)
@pytest.mark.parametrize("noise", [0.0, 3.0])
def test_empty_columns_are_nan(name, noise):
    image, centre, gap = line_with_gap(noise)
    res = registry.load(name).extract(image)
    res.validate(image.shape[1])
    assert np.isnan(res.rows[gap]).all(), f"{name} fabricated rows on background-only columns"
    assert np.isnan(res.peak[gap]).all()
    # Line columns are found (robust's segments need >= 10 columns: both halves are 20 wide).
    assert np.isfinite(res.rows[~gap]).all()
    assert np.abs(res.rows[~gap] - centre[~gap]).max() < 0.6


@pytest.mark.parametrize("name", BUILTINS)
def test_explicit_threshold_rejects_weak_line(name):
    image, _, gap = line_with_gap()
    assert np.isnan(registry.load(name).extract(image, threshold=200).rows).all()
    assert np.isfinite(registry.load(name).extract(image, threshold=100).rows[~gap]).all()


@pytest.mark.parametrize("name", BUILTINS)
def test_roi_restricts_search(name):
    w = 40
    bright = gaussian_line(np.full(w, 20.3), 1.5, height=120, amplitude=220.0)
    dim = gaussian_line(np.full(w, 80.6), 1.5, height=120, amplitude=120.0)
    image = bright + dim - 0.0
    res_all = registry.load(name).extract(image)
    res_roi = registry.load(name).extract(image, roi=(50, 120))
    assert np.abs(res_roi.rows - 80.6).max() < 0.6
    if name != "robust":  # robust's default policy is continuity: two full-width lines tie, brighter wins
        assert np.abs(res_all.rows - 20.3).max() < 0.6
    # Rows are image rows, not ROI rows; nothing outside the ROI is returned.
    assert (res_roi.rows >= 50).all()


@pytest.mark.parametrize("name", BUILTINS)
def test_output_inside_image(name):
    # Lines partly outside the frame (top and bottom edge) must not produce rows outside [-0.5, H-0.5].
    w = 30
    centre = np.concatenate([np.full(w // 2, -0.45), np.full(w - w // 2, 19.4)])
    image = gaussian_line(centre, 1.0, height=20, amplitude=200.0)
    rows = registry.load(name).extract(image).rows
    finite = rows[np.isfinite(rows)]
    assert ((finite >= -0.5) & (finite <= 19.5)).all()


@pytest.mark.parametrize("name", BUILTINS)
def test_bad_input(name):
    ext = registry.load(name)
    good = gaussian_line(np.full(8, 10.0), 1.5, height=30)
    with pytest.raises(ExtractorInputError, match="2-D"):
        ext.extract(good[None])
    with pytest.raises(ExtractorInputError, match="dtype"):
        ext.extract(good.astype(np.int32))
    with pytest.raises(ExtractorInputError, match="dtype"):
        ext.extract(good.astype(bool))
    nan = good.copy()
    nan[3, 3] = np.nan
    with pytest.raises(ExtractorInputError, match="NaN"):
        ext.extract(nan)
    with pytest.raises(ExtractorInputError, match="roi"):
        ext.extract(good, roi=(20, 20))
    with pytest.raises(ExtractorInputError, match="roi"):
        ext.extract(good, roi=(40, 50))
    with pytest.raises(ExtractorInputError, match="unknown parameter"):
        ext.extract(good, no_such_param=1)
    with pytest.raises(ExtractorInputError, match="policy"):
        ext.extract(good, policy="loudest")
    with pytest.raises(ExtractorInputError, match="half_width"):
        ext.extract(good, half_width=0)
    with pytest.raises(ExtractorInputError, match="threshold"):
        ext.extract(good, threshold=-1)


@pytest.mark.parametrize(
    ("name", "param", "value"),
    [
        ("blais_rioux", "order", 6),
        ("fir_peak", "cutoff", 0.9),
        ("fir_peak", "taps", 0),
        ("steger", "sigma", 0.0),
        ("gaussian", "floor", 1.5),
        ("plateau_center", "edge_level", 1.0),
        ("robust", "min_segment", -1),
    ],
)
def test_bad_specific_parameter(name, param, value):
    with pytest.raises(ExtractorInputError, match=param):
        registry.load(name).extract(np.zeros((10, 4)), **{param: value})


@pytest.mark.parametrize("name", BUILTINS)
def test_contract_metadata(name):
    ext = registry.load(name)
    assert ext.trusted and ext.name == name and ext.description and ext.reference
    names = [p.name for p in ext.parameters]
    assert {"threshold", "half_width", "policy", "min_separation"} <= set(names)
    assert len(names) == len(set(names))
    doc = type(ext).__doc__
    for section in ("Parameters", "Returns", "References"):
        assert section in doc, f"{name} docstring lacks {section}"
    # Every documented parameter is accepted with its default.
    res = ext.extract(np.zeros((10, 4)), **{p.name: p.default for p in ext.parameters})
    assert isinstance(res, LineResult) and np.isnan(res.rows).all()


def test_single_row_and_tiny_images():
    for name in BUILTINS:
        ext = registry.load(name)
        assert ext.extract(np.zeros((1, 5), dtype=np.uint8)).rows.shape == (5,)
        assert ext.extract(np.full((3, 1), 7.0)).rows.shape == (1,)

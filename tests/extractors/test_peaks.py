"""Multi-peak policies and the shared kernels."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line
from extractors import columns, kernels, peaks, registry

W = 80
LINE, ABOVE, BELOW = 30.25, 10.4, 60.6
COLS_ABOVE, COLS_BELOW = slice(10, 21), slice(50, 63)


def glint_image(noise: float = 0.0) -> np.ndarray:
    """Line at row 30.25 in every column; brighter glints at 10.4 (cols 10-20) and 60.6 (cols 50-62)."""
    image = gaussian_line(np.full(W, LINE), 1.5, height=90, amplitude=150.0, background=20.0)
    glint = gaussian_line(np.full(W, ABOVE), 1.2, height=90, amplitude=220.0)
    image[:, COLS_ABOVE] += glint[:, COLS_ABOVE]
    glint = gaussian_line(np.full(W, BELOW), 1.2, height=90, amplitude=220.0)
    image[:, COLS_BELOW] += glint[:, COLS_BELOW]
    image += np.random.default_rng(1).normal(0.0, noise, image.shape)
    return np.clip(image, 0, 255)


def expected(policy: str) -> np.ndarray:
    out = np.full(W, LINE)
    if policy in ("brightest", "first"):
        out[COLS_ABOVE] = ABOVE
    if policy in ("brightest", "last"):
        out[COLS_BELOW] = BELOW
    return out


@pytest.mark.parametrize("policy", peaks.POLICIES)
@pytest.mark.parametrize("name", ["cog", "gaussian", "steger", "parabola", "robust"])
@pytest.mark.parametrize("noise", [0.0, 2.0])
def test_policy_picks_the_right_peak(policy, name, noise):
    kw = {"hessian_check": False} if name == "steger" else {}
    rows = registry.load(name).extract(glint_image(noise), policy=policy, half_width=5, **kw).rows
    np.testing.assert_allclose(rows, expected(policy), atol=0.25)


def test_select_peaks_found_mask_and_threshold():
    image = glint_image()
    image[:, 70:] = 20.0  # nothing in the last columns
    for policy in ("first", "last", "continuity"):
        rows, found = peaks.select_peaks(image, policy, threshold=10.0, min_separation=5)
        assert not found[70:].any() and found[:70].all()
        # A threshold above the line's height (130 counts) leaves only the glints.
        rows, found = peaks.select_peaks(image, policy, threshold=160.0, min_separation=5)
        glints = np.zeros(W, dtype=bool)
        glints[COLS_ABOVE] = glints[COLS_BELOW] = True
        np.testing.assert_array_equal(found, glints)
    with pytest.raises(ValueError, match="policy"):
        peaks.select_peaks(image, "loudest")


def test_candidates_one_per_plateau():
    col = np.array([0, 5, 9, 9, 9, 9, 5, 0, 0, 7, 3, 0], dtype=np.uint8)[:, None]
    cand = peaks.candidate_mask(col, threshold=1.0, min_separation=2)
    assert np.nonzero(cand[:, 0])[0].tolist() == [2, 9]


def test_continuity_prefers_long_segment_over_brighter_glint():
    image = glint_image()
    seg = peaks.link_segments(peaks.candidate_mask(image, 10.0, 5), max_jump=3, max_gap=2)
    assert seg[30, 0] == W  # the line: one segment over all columns
    assert seg[10, 15] == 11 and seg[61, 55] == 13  # the glints


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
@pytest.mark.parametrize(
    "shape", [(480, 64), (33, 7), (1, 5), (40, 1), (257, 3), (1000, 9)]
)  # uint8 blocks: 256 rows
def test_argmax_kernels_match_numpy(dtype, shape):
    rng = np.random.default_rng(3)
    a = rng.integers(0, 40, size=shape).astype(dtype)  # many ties: first maximum must win
    ref = a.argmax(axis=0)
    np.testing.assert_array_equal(peaks.column_argmax(a), ref)
    np.testing.assert_array_equal(kernels.column_argmax(a), ref)
    np.testing.assert_array_equal(peaks.column_argmax(np.asfortranarray(a)), ref)


@pytest.mark.parametrize("dtype", [np.uint8, np.float64])
def test_band_kernel_matches_numpy(dtype):
    rng = np.random.default_rng(4)
    a = rng.integers(0, 200, size=(50, 30)).astype(dtype)
    centre = rng.integers(0, 50, size=30)
    fast = kernels.gather_band(a, centre, 9, 4, 3)
    slow = kernels.gather_band_numpy(a, centre, 9, 4, 3)
    for f, s in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(f, s)
    _, plateau_mid, _ = kernels.peak_plateau(a, centre, 8, True)
    run_slow = columns.plateau_runs(a, centre, a[centre, np.arange(30)], 8)
    np.testing.assert_array_equal(plateau_mid, centre + (run_slow - 1) / 2.0)


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_fused_peak_and_finish_kernels_match_numpy(dtype, monkeypatch):
    """The plateau pass and the result pass, compiled against their numpy forms, bit for bit:
    clipped runs (up to the frame's end and past max_run), rows on and past the [-0.5, H - 0.5]
    limits, NaN offsets, columns not found or below the threshold, with and without a width."""
    rng = np.random.default_rng(8)
    h, w = 40, 300
    a = rng.integers(0, 30, size=(h, w)).astype(dtype)
    centre = rng.integers(0, h, size=w)
    for c in range(0, w, 7):  # runs of equal maxima, some reaching the last row
        a[centre[c] : centre[c] + rng.integers(1, 12), c] = 250
    found = rng.random(w) < 0.8
    background = rng.uniform(0, 40, w)
    offset = rng.uniform(-3, 3, w)
    offset[::11] = np.nan
    offset[5], offset[6] = -0.5 - (centre[5] + 2), h - 0.5 - (centre[6] + 2)  # exactly on the limits
    peak, width, saturated = rng.uniform(0, 300, w), rng.uniform(0.5, 3, w), rng.random(w) < 0.3

    def both(fn, *args):
        fast = fn(*args)
        with monkeypatch.context() as m:
            m.setattr(kernels, "HAVE_NUMBA", False)
            slow = fn(*args)
        return fast, slow

    for to_plateau in (True, False):
        for f, s in zip(*both(kernels.peak_plateau, a, centre, 8, to_plateau), strict=True):
            assert f.dtype == s.dtype and np.array_equal(f, s)
    for wid in (width, None):
        fast, slow = both(
            kernels.finish_columns, found, peak, background, 20.0, 2, centre, offset, h, peak, wid, saturated
        )
        for f, s in zip(fast, slow, strict=True):
            assert (f is None) == (s is None)
            if f is not None:
                assert f.dtype == s.dtype and np.array_equal(f, s, equal_nan=True)
    rows = fast[0]
    assert np.isfinite(rows).sum() > w // 2 and not np.isfinite(rows[~found]).any()
    assert rows[5] == -0.5 or not found[5] or peak[5] - background[5] <= 20


@pytest.mark.parametrize("name", registry.builtin_names())
def test_numpy_fallback_gives_identical_results(name, monkeypatch):
    image = np.clip(np.rint(glint_image(noise=2.0)), 0, 255).astype(np.uint8)
    image[40:44, 30:34] = 255  # a clipped blob, to exercise the plateau path
    fast = registry.load(name).extract(image)
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)
    slow = registry.load(name).extract(image)
    # Same columns found; rows equal up to summation order (the fused fits add samples one by
    # one, numpy's matrix products pairwise: 7e-15 px seen).
    np.testing.assert_array_equal(np.isnan(fast.rows), np.isnan(slow.rows))
    np.testing.assert_allclose(fast.rows, slow.rows, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.saturated, slow.saturated)
    for fast_v, slow_v in ((fast.width, slow.width), (fast.peak, slow.peak)):
        if fast_v is not None:
            np.testing.assert_allclose(fast_v, slow_v, rtol=1e-9, atol=1e-9)

"""The extractor contract on degenerate inputs: one table, every registered extractor.

``EXPECTED[case][extractor]`` is the written-down answer:

* ``NAN``: every column NaN (no line is defined);
* ``RAISES``: ``ExtractorInputError`` (the contract for NaN/inf pixels, ``extractors.base.check_image``);
* ``Row(value, tol)``: the case's line columns hold ``value`` within ``tol`` px, the others NaN;
* ``Between(lo, hi)``: the line columns lie in [lo, hi] (e.g. pixel locking pulls a narrow
  line's row towards the pixel centre), the others NaN;
* ``Like(reference_case, tol)``: the rows equal those of another case (scale invariance), within tol.

Where an extractor does not (yet) give the answer the contract calls for, the entry is wrapped in
``Bug(...)``: the test is a strict xfail that names the defect, so fixing it turns the xfail into a
failure that asks for the table to be updated. An extractor missing from a row of the table fails
the test: a newly registered extractor must get its answers written down.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line
from extractors import registry
from extractors.base import ExtractorInputError

NAMES = registry.builtin_names()
SUBPIXEL = (
    "blais_rioux",
    "cog",
    "cog_window",
    "fir_peak",
    "gaussian",
    "parabola",
    "plateau_center",
    "robust",
    "steger",
)


def line(h, w, centre, sigma, amp, bg, dtype, clip=None) -> np.ndarray:
    """Pixel-integrated Gaussian line at ``centre`` in every column (rounded for integer dtypes)."""
    img = gaussian_line(np.full(w, float(centre)), sigma, height=h, amplitude=amp, background=bg)
    if clip is not None:
        img = np.minimum(img, clip)
    if np.dtype(dtype).kind in "ui":
        img = np.rint(img)
    return img.astype(dtype)


def _hot_pixel():
    img = np.zeros((32, 16), np.uint8)
    img[20, 8] = 200
    return img


def _saturated_column():
    img = line(32, 16, 15.0, 2.0, 100, 10, "uint8")
    img[:, 5] = 255
    return img


def _with(value):
    def build():
        img = line(32, 16, 15.0, 2.0, 100, 10, "float32")
        img[3, 4] = value
        return img

    return build


@dataclasses.dataclass(frozen=True)
class Case:
    """A degenerate frame and the columns where a line exists (None: all)."""

    build: object
    line_cols: tuple | None = None


CASES = {
    "zeros": Case(lambda: np.zeros((32, 16), np.uint8)),
    "constant_float": Case(lambda: np.full((32, 16), 100.0, np.float32)),
    "all_full_scale_uint16": Case(lambda: np.full((32, 16), 65535, np.uint16)),
    "single_hot_pixel": Case(_hot_pixel, (8,)),
    "saturated_full_column": Case(_saturated_column, tuple(c for c in range(16) if c != 5)),
    "nan_pixel": Case(_with(np.nan)),
    "inf_pixel": Case(_with(np.inf)),
    "minus_inf_pixel": Case(_with(-np.inf)),
    "ordinary_scale": Case(lambda: line(48, 16, 20.3, 2.0, 100.0, 1.0, "float32")),
    "near_float32_max": Case(lambda: line(48, 16, 20.3, 2.0, 3.0e38, 3.0e36, "float32")),
    "float64_1e200": Case(lambda: line(48, 16, 20.3, 2.0, 1e200, 1e198, "float64")),
    "one_row_uint8": Case(lambda: np.full((1, 16), 50, np.uint8)),
    "one_row_float_ramp": Case(lambda: np.arange(16, dtype=np.float32)[None]),
    "one_column_line": Case(lambda: line(48, 1, 20.3, 2.0, 150, 10, "uint8")),
    "narrow_sigma_0.3": Case(lambda: line(48, 16, 20.3, 0.3, 200, 10, "float32")),
    "wide_sigma_20": Case(lambda: line(240, 16, 120.3, 20.0, 200, 10, "float32")),
    # Clipped at 16-bit full scale: rows 26..34 read 65535 (a plateau symmetric about 30.0 px).
    "uint16_full_scale_line": Case(
        lambda: line(64, 16, 30.3, 3.0, 3 * 65535, 1000, "float64", 65535).astype(np.uint16)
    ),
}


@dataclasses.dataclass(frozen=True)
class Row:
    value: float
    tol: float = 1e-9


@dataclasses.dataclass(frozen=True)
class Between:
    lo: float
    hi: float


@dataclasses.dataclass(frozen=True)
class Like:
    case: str
    tol: float = 1e-6


@dataclasses.dataclass(frozen=True)
class Bug:
    """The contract's answer, not yet what the extractor gives; ``reason`` names the defect."""

    expected: object
    reason: str


NAN, RAISES = "nan", "raises"


def every(expectation, **overrides):
    """The same expectation for every built-in, with per-extractor overrides."""
    out = {name: expectation for name in ("max",) + SUBPIXEL}
    out.update(overrides)
    return out


EXPECTED = {
    # No line anywhere: nothing to find.
    "zeros": every(NAN),
    "constant_float": every(NAN),
    "all_full_scale_uint16": every(NAN),
    # One bright pixel: the point estimators report its row; the estimators that need a line
    # shape or extent do not (gaussian: < 3 samples above the floor; plateau_center: log of the
    # zero neighbours; robust: a 1-column segment is shorter than min_segment = 10).
    "single_hot_pixel": every(
        Row(20.0),
        gaussian=NAN,
        plateau_center=NAN,
        robust=NAN,
        steger=Bug(
            NAN,
            "steger's Hessian line test is decided by rounding for an isotropic blob: the Hessian "
            "of a single hot pixel on a 0 background has two equal eigenvalues, its eigenvector is "
            "arbitrary and the pixel is accepted as a line point (rejected on a background of 10)",
        ),
    ),
    # A column saturated from top to bottom has no line; the symmetric line elsewhere sits
    # exactly on row 15 for every estimator.
    "saturated_full_column": every(Row(15.0, 1e-6)),
    # The contract: NaN/inf pixels are an input error (extractors.base.check_image).
    "nan_pixel": every(RAISES),
    "inf_pixel": every(RAISES),
    "minus_inf_pixel": every(RAISES),
    # A sigma = 2 px line: every estimator within its documented accuracy of 20.3.
    "ordinary_scale": every(Row(20.3, 0.02), max=Row(20.0)),
    # Scale invariance up to float32 max and far beyond in float64 (sums are float64).
    "near_float32_max": every(Like("ordinary_scale", 1e-5)),
    "float64_1e200": every(
        Like("ordinary_scale", 1e-5),
        gaussian=Bug(Like("ordinary_scale", 1e-5), "gaussian squares y (weights y^2): overflow above ~1e154"),
    ),  # steger's Hessian eigenvalues use hypot, which does not overflow where squaring did
    # One row: no background rows, no profile: undefined.
    "one_row_uint8": every(NAN),
    "one_row_float_ramp": every(NAN),
    # One column still holds a full profile; robust needs a 10-column segment.
    "one_column_line": every(Row(20.3, 0.02), max=Row(20.0), robust=NAN),
    # sigma = 0.3 px: pixel locking pulls the row towards the pixel centre (20.0); the log-domain
    # fits (gaussian, plateau_center's 3-point Gaussian) overshoot slightly instead.
    "narrow_sigma_0.3": every(
        Between(20.0, 20.3),
        max=Row(20.0),
        gaussian=Between(20.3, 20.4),
        plateau_center=Between(20.3, 20.4),
    ),
    # sigma = 20 px: the +-6 px window truncates the line; COG-based estimators are pulled towards
    # the integer peak (120), the derivative and fit estimators stay on 120.3.
    "wide_sigma_20": every(
        Row(120.3, 0.03),
        max=Row(120.0),
        cog=Between(120.0, 120.3),
        cog_window=Between(120.0, 120.3),
        robust=Between(120.0, 120.3),
    ),
    # Clipped plateau at 16-bit full scale: the clip-aware estimators recover 30.3; max and
    # parabola return the plateau midpoint (30.0); COG-type estimators are biased by the window;
    # zero-crossing operators find no sign change next to a plateau wider than themselves.
    "uint16_full_scale_line": every(
        Between(30.1, 30.4),
        max=Row(30.0),
        parabola=Row(30.0),
        gaussian=Row(30.3, 0.01),
        plateau_center=Row(30.3, 0.01),
        blais_rioux=NAN,
        fir_peak=NAN,
        # The textbook's window sits on the plateau's first row (26) and cuts off its lower half:
        # pulled up by ~2 px (28.27 measured).
        cog_window=Between(27.5, 29.0),
        robust=Bug(
            Between(30.1, 30.4),
            "robust finds the peak on the smoothed column (the plateau's middle), then the shared "
            "plateau step (extractors/columns.py) walks the run of equal maxima only downwards from "
            "there and moves the window into the plateau's lower half: 30.93 px instead of cog's "
            "30.21 px (robust with sigma=0 gives 30.21)",
        ),
    ),
}


def rows_of(name: str, image: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings are reported as Bug rows
        return np.asarray(registry.load(name).extract(image).rows)


def check(name: str, case_name: str, expectation) -> None:
    case = CASES[case_name]
    image = case.build()
    if expectation == RAISES:
        with pytest.raises(ExtractorInputError):
            registry.load(name).extract(image)
        return
    rows = rows_of(name, image)
    w = image.shape[1]
    assert rows.shape == (w,)
    line_cols = np.zeros(w, dtype=bool)
    line_cols[list(case.line_cols) if case.line_cols is not None else slice(None)] = True
    if expectation == NAN:
        assert np.isnan(rows).all(), rows
        return
    if isinstance(expectation, Like):
        ref = rows_of(name, CASES[expectation.case].build())
        assert np.array_equal(np.isnan(rows), np.isnan(ref)), (rows, ref)
        np.testing.assert_allclose(rows, ref, atol=expectation.tol, rtol=0)
        return
    assert np.isnan(rows[~line_cols]).all(), rows
    got = rows[line_cols]
    assert np.isfinite(got).all(), rows
    if isinstance(expectation, Row):
        np.testing.assert_allclose(got, expectation.value, atol=expectation.tol, rtol=0)
    elif isinstance(expectation, Between):
        assert np.all((got >= expectation.lo) & (got <= expectation.hi)), (got, expectation)
    else:
        raise AssertionError(f"unknown expectation {expectation!r}")


def _params():
    for case_name, table in EXPECTED.items():
        for name in NAMES:
            expectation = table.get(name)
            marks = []
            if isinstance(expectation, Bug):
                marks = [pytest.mark.xfail(strict=True, reason=expectation.reason)]
                expectation = expectation.expected
            yield pytest.param(name, case_name, expectation, id=f"{case_name}-{name}", marks=marks)


def test_every_case_has_an_expectation_table():
    assert set(EXPECTED) == set(CASES)


@pytest.mark.parametrize(("name", "case_name", "expectation"), list(_params()))
def test_contract(name, case_name, expectation):
    assert expectation is not None, f"no expected answer written down for {name!r} on {case_name!r}"
    check(name, case_name, expectation)

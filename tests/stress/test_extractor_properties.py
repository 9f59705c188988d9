"""Property tests of every registered extractor on synthetic Gaussian lines (Hypothesis).

Each property runs twice: under the deterministic ``ci`` profile in the default run, and under the
``stress`` profile (many more examples, ``-m stress``). Profiles are registered in
``tests/conftest.py``; ``HYPOTHESIS_PROFILE`` picks the default-run one.

Properties (line kept at least ``MARGIN`` rows from the borders, amplitude well above the
auto-threshold, no saturation):

* sanity: rows have shape (W,), are finite or NaN and lie in [-0.5, H - 0.5]; never an exception,
  also on arbitrary finite frames (``test_any_finite_frame``);
* shift: moving the content down by k rows (padding with the background, no wrap) adds exactly k;
* scale: multiplying a float32 frame by c > 0 leaves the rows unchanged (exactly for powers of two,
  to float32 rounding otherwise); integer frames only with power-of-two factors that stay exact
  and below full scale;
* flip: flipping the frame vertically maps rows to H - 1 - rows.

What each extractor really does where it departs from a property (vertical flip of a column
whose maximum is tied) is written down in ``FLIP_ON_TIES`` below.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bench.model.line_frames import DTYPES, LineSpec, line_frame, shift_rows
from extractors import registry

NAMES = registry.builtin_names()
EXTRACTORS = {name: registry.load(name) for name in NAMES}
#: Largest row shift tried, px.
MAX_SHIFT = 6
#: Rows kept free between the line (± 4 sigma) and the borders, after any shift: the widest
#: estimator support (fir_peak's 2 * taps + 5 rows, steger's 4 sigma + 2, background rows).
MARGIN = 20
#: Rounding of float64 arithmetic on row coordinates (k + offset vs offset + k).
EXACT_PX = 1e-8
#: float32 rounding of a frame scaled by a non-power-of-two factor moves rows by < 4e-6 px.
FLOAT32_SCALE_PX = 2e-5

#: Found by these tests: the integer window centre of a *tied* maximum is its upper sample
#: (``centre + (run - 1) // 2`` for an even plateau run), so after a vertical flip the estimator
#: works one row off in a column whose maximum is tied (common on uint8 frames, rare on uint16,
#: absent on float32). What each extractor does then, on tied columns only:
#:
#: * ``"moves"``: the window estimators (cog, gaussian, robust's final COG) use every sample of
#:   ``+-half_width``; a window one row off truncates the line differently and the row moves
#:   (measured up to 0.33 px for cog, 0.29 px robust, 0.07 px gaussian on sigma ~4 px lines), never
#:   by a whole pixel;
#: * ``"may_lose"``: the zero-crossing / Newton estimators (blais_rioux, fir_peak, steger) accept a
#:   crossing only within 1 px of the integer peak; with noise the tied peak can sit > 1 px from
#:   the crossing in one orientation only, so the column is NaN there. Where both find it, the
#:   rows agree exactly (the operators are background-free and position-invariant).
#:
#: max, parabola and plateau_center return the tie's exact midpoint and flip exactly on such
#: runs (``"midpoint"``). Samples tied at the maximum that are *not* adjacent (noise on uint8) make
#: every extractor start from the first of them, so the two orientations may work on different
#: peaks: the column may be NaN in one orientation, and the rows stay within the tied samples'
#: span + 1 px (checked for all). Untied columns flip exactly for every extractor. (blais_rioux
#: once lost columns whose operator is exactly 0 on a sample next to the peak in one orientation
#: only; it now takes the crossing nearest the peak from a wider search, which finds it in both.)
FLIP_ON_TIES = {
    "cog": "moves",
    # Its window sits on the first tied sample by design, the other end after a flip.
    "cog_window": "moves",
    "gaussian": "moves",
    "robust": "moves",
    "blais_rioux": "may_lose",
    "fir_peak": "may_lose",
    "steger": "may_lose",
}


def zero_operator_at_peak(frame: np.ndarray, order: int = 4) -> np.ndarray:
    """(W,) bool: the Blais-Rioux operator ``g(i) = sum_k f(i - k) - f(i + k)`` is exactly 0 at
    one of the rows p - 1, p, p + 1 around the column's (first) maximum p."""
    f = frame.astype(np.float64)
    h = f.shape[0]
    p = f.argmax(axis=0)
    cols = np.arange(f.shape[1])
    zero = np.zeros(f.shape[1], dtype=bool)
    for s in (-1, 0, 1):
        g = np.zeros(f.shape[1])
        for k in range(1, order // 2 + 1):
            g += f[np.clip(p + s - k, 0, h - 1), cols] - f[np.clip(p + s + k, 0, h - 1), cols]
        zero |= g == 0
    return zero


def rows_of(name: str, frame: np.ndarray) -> np.ndarray:
    rows = np.asarray(EXTRACTORS[name].extract(frame).rows)
    h, w = frame.shape
    assert rows.shape == (w,), rows.shape
    assert rows.dtype.kind == "f"
    assert not np.isinf(rows).any(), rows
    finite = rows[np.isfinite(rows)]
    assert np.all((finite >= -0.5) & (finite <= h - 0.5)), finite
    return rows


@st.composite
def line_specs(draw, dtypes=DTYPES, noise=True, headroom=1.0) -> LineSpec:
    """A frame with one unsaturated Gaussian line well inside it; background + amplitude stay
    below ``0.9 / headroom`` of full scale (headroom 2: the frame can be doubled exactly)."""
    dtype = draw(st.sampled_from(dtypes))
    sigma = draw(st.floats(0.8, 4.0))
    width = draw(st.integers(12, 40))
    slope = draw(st.floats(-0.15, 0.15))
    margin = MARGIN + MAX_SHIFT + math.ceil(4 * sigma) + math.ceil(abs(slope) * width / 2)
    height = draw(st.integers(2 * margin + 1, 2 * margin + 40))
    centre = draw(st.floats(margin, height - 1 - margin))
    background = draw(st.floats(0.0, 0.2)) / headroom
    amplitude = draw(st.floats(0.2, 0.7)) / headroom
    level = draw(st.sampled_from([0.0, 1.0])) * draw(st.floats(0.001, 0.03)) if noise else 0.0
    seed = draw(st.integers(0, 2**32 - 1))
    return LineSpec(height, width, centre, slope, sigma, amplitude, background, level, dtype, seed)


def tied_maximum(frame: np.ndarray) -> np.ndarray:
    """(W,) bool: the column's maximum occurs more than once."""
    return (frame == frame.max(axis=0, keepdims=True)).sum(axis=0) > 1


# ------------------------------------------------------------------------------ property bodies


def check_shift(name: str, spec: LineSpec, k: int) -> None:
    frame, background = line_frame(spec)
    base = rows_of(name, frame)
    moved = rows_of(name, shift_rows(frame, k, background))
    assert np.array_equal(np.isnan(base), np.isnan(moved)), (base, moved)
    np.testing.assert_allclose(moved, base + k, atol=EXACT_PX, rtol=0)
    # A line far above threshold is found in every column by every extractor.
    assert np.isfinite(base).mean() >= 0.8, base


def check_scale(name: str, spec: LineSpec, factor: float) -> None:
    frame, _ = line_frame(spec)
    base = rows_of(name, frame)
    if frame.dtype == np.float32:
        scaled = (frame.astype(np.float64) * factor).astype(np.float32)
        exact = math.frexp(factor)[0] == 0.5  # powers of two scale float32 exactly
    else:
        # Integer frames: the largest power of two up to ``factor`` (at least 2) that keeps the
        # line below full scale, so the scaled frame is exact (specs leave a factor 2 of headroom).
        top = np.iinfo(frame.dtype).max
        power = max(1, min(int(math.log2(max(factor, 2.0))), int(math.log2((top - 1) / frame.max()))))
        assert frame.max() * 2**power < top
        scaled = (frame.astype(np.int64) * 2**power).astype(frame.dtype)
        exact = True
    out = rows_of(name, scaled)
    assert np.array_equal(np.isnan(base), np.isnan(out)), (base, out)
    np.testing.assert_allclose(out, base, atol=EXACT_PX if exact else FLOAT32_SCALE_PX, rtol=0)


def tie_runs(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column: whether the samples equal to the maximum form one contiguous run, and the
    distance (rows) between the first and the last of them."""
    at_max = frame == frame.max(axis=0, keepdims=True)
    rows = np.arange(frame.shape[0])[:, None]
    first = np.where(at_max, rows, frame.shape[0]).min(axis=0)
    last = np.where(at_max, rows, -1).max(axis=0)
    return at_max.sum(axis=0) == last - first + 1, (last - first).astype(np.float64)


def check_flip(name: str, spec: LineSpec) -> None:
    frame, _ = line_frame(spec)
    h = frame.shape[0]
    base = rows_of(name, frame)
    flipped = rows_of(name, np.ascontiguousarray(frame[::-1]))
    mirrored = h - 1 - base
    tied = tied_maximum(frame)
    contiguous, span = tie_runs(frame)
    rule = FLIP_ON_TIES.get(name, "midpoint")
    exact = ~tied | (contiguous if rule == "midpoint" else False)
    both = np.isfinite(base) & np.isfinite(flipped)
    assert np.array_equal(np.isnan(base[exact]), np.isnan(flipped[exact])), (base, flipped)
    np.testing.assert_allclose(flipped[exact], mirrored[exact], atol=EXACT_PX, rtol=0)
    # Contiguous ties: a window one row off.
    run = tied & contiguous & ~exact
    if rule == "moves":
        assert np.array_equal(np.isnan(base[run]), np.isnan(flipped[run])), (base, flipped)
        assert np.all(np.abs(flipped[run] - mirrored[run]) < 1.0), (flipped[run], mirrored[run])
    elif rule == "may_lose":
        np.testing.assert_allclose(flipped[run & both], mirrored[run & both], atol=EXACT_PX, rtol=0)
    # Separate samples tied at the maximum: the first one is taken, so the two orientations may
    # work on different peaks; the rows stay within the tied samples' span (+ 1 px of estimator).
    apart = tied & ~contiguous & both
    assert np.all(np.abs(flipped[apart] - mirrored[apart]) <= span[apart] + 1.0), (flipped, mirrored)


def check_any_finite_frame(name: str, frame: np.ndarray) -> None:
    rows_of(name, frame)


finite_frames = st.one_of(
    hnp.arrays(np.uint8, hnp.array_shapes(min_dims=2, max_dims=2, max_side=24)),
    hnp.arrays(np.uint16, hnp.array_shapes(min_dims=2, max_dims=2, max_side=24)),
    hnp.arrays(
        np.float32,
        hnp.array_shapes(min_dims=2, max_dims=2, max_side=24),
        elements=st.floats(width=32, allow_nan=False, allow_infinity=False),
    ),
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=2, max_dims=2, max_side=24),
        elements=st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False),
    ),
)
shifts = st.integers(-MAX_SHIFT, MAX_SHIFT)
factors = st.one_of(st.sampled_from([0.25, 0.5, 2.0, 4.0, 256.0]), st.floats(1e-3, 1e3))
HC = [HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.differing_executors]


# --------------------------------------------------------------------- default run (ci profile)


#: Found by the stress run: a broad (sigma 4), noisy line whose raw maximum sits a few rows off
#: the smoothed peak; fir_peak once looked for its zero crossing next to the maximum only and lost
#: 21 % of the columns.
BROAD_NOISY_LINE = LineSpec(104, 19, 60.875, 0.0, 4.0, 0.5, 0.0, 0.0234375, "uint16", 113)


@pytest.mark.parametrize("name", NAMES)
@settings(suppress_health_check=HC)
@given(spec=line_specs(), k=shifts)
@example(spec=BROAD_NOISY_LINE, k=0)
def test_shift(name, spec, k):
    check_shift(name, spec, k)


@pytest.mark.parametrize("name", NAMES)
@settings(suppress_health_check=HC)
@given(spec=line_specs(headroom=2.0), factor=factors)
def test_scale(name, spec, factor):
    check_scale(name, spec, factor)


@pytest.mark.parametrize("name", NAMES)
@settings(suppress_health_check=HC)
@given(spec=line_specs())
def test_flip(name, spec):
    check_flip(name, spec)


@pytest.mark.parametrize("name", NAMES)
@settings(suppress_health_check=HC)
@given(frame=finite_frames)
def test_any_finite_frame(name, frame):
    check_any_finite_frame(name, frame)


def test_flip_exemption_is_needed_for_ties_only():
    """The documented tie asymmetry is real (cog on a tied uint8 peak) and limited to ties."""
    spec = LineSpec(80, 16, 40.5, 0.0, 3.5, 0.5, 0.1, 0.0, "uint8")
    frame, _ = line_frame(spec)
    assert tied_maximum(frame).all()  # centre on a half-integer: the two middle rows tie
    base, flipped = rows_of("cog", frame), rows_of("cog", np.ascontiguousarray(frame[::-1]))
    assert np.abs(flipped - (79 - base)).max() > 0.01
    # The tie's exact midpoint from the 3-sample estimators.
    assert np.allclose(rows_of("parabola", frame), 40.5)
    assert np.allclose(rows_of("max", frame), 40.5)


# --------------------------------------------------------------------- stress (-m stress)

STRESS = settings.get_profile("stress")


@pytest.mark.stress
@pytest.mark.parametrize("name", NAMES)
@settings(STRESS, suppress_health_check=HC)
@given(spec=line_specs(), k=shifts)
def test_shift_stress(name, spec, k):
    check_shift(name, spec, k)


@pytest.mark.stress
@pytest.mark.parametrize("name", NAMES)
@settings(STRESS, suppress_health_check=HC)
@given(spec=line_specs(headroom=2.0), factor=factors)
def test_scale_stress(name, spec, factor):
    check_scale(name, spec, factor)


@pytest.mark.stress
@pytest.mark.parametrize("name", NAMES)
@settings(STRESS, suppress_health_check=HC)
@given(spec=line_specs())
def test_flip_stress(name, spec):
    check_flip(name, spec)


@pytest.mark.stress
@pytest.mark.parametrize("name", NAMES)
@settings(STRESS, suppress_health_check=HC)
@given(frame=finite_frames)
def test_any_finite_frame_stress(name, frame):
    check_any_finite_frame(name, frame)


def test_blais_rioux_flips_exactly_where_its_operator_is_zero_on_a_sample():
    """The case that used to be NaN in one orientation only: the operator is exactly 0 on a
    sample next to the peak; both orientations now find the crossing, mirrored exactly."""
    spec = LineSpec(87, 16, 48.0, 0.0, 3.0, 0.5, 0.0, 0.0234375, "uint8", 0)
    frame, _ = line_frame(spec)
    assert zero_operator_at_peak(frame).any()
    base = rows_of("blais_rioux", frame)
    flipped = rows_of("blais_rioux", np.ascontiguousarray(frame[::-1]))
    assert np.isfinite(base).all() and np.isfinite(flipped).all()
    np.testing.assert_allclose(flipped, frame.shape[0] - 1 - base, atol=EXACT_PX, rtol=0)

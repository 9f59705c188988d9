"""Multi-peak policy: which of a column's candidate peaks is the laser line.

A column may hold several peaks (specular glints, ghost reflections off a window, a second
bounce). *Candidates* are local maxima that exceed the column background by ``threshold``
counts and dominate a window of ``+-min_separation`` rows. The policy picks one per column:

``brightest``
    The column's maximum (fast path: a blockwise argmax, no candidate search).
``first`` / ``last``
    The candidate with the smallest / largest row.
``continuity``
    The candidate belonging to the longest *segment*: candidates in neighbouring columns
    (up to ``max_gap`` columns apart) whose rows differ by at most ``max_jump`` px are linked;
    a real line forms one long segment, glints short ones. Ties go to the brighter candidate.

Rows are ROI rows (0 = first row of the array passed in).
"""

from __future__ import annotations

import numpy as np

POLICIES = ("brightest", "first", "last", "continuity")

#: Rows per block of the blockwise argmax (uint8 max over a block is a SIMD-friendly reduction).
ARGMAX_BLOCK = 16
#: Rows sampled (stride) for the per-column median background of the candidate search.
BACKGROUND_STRIDE = 8


def column_argmax(a: np.ndarray) -> np.ndarray:
    """Row of the first maximum of every column.

    Parameters
    ----------
    a : (H, W) array

    Returns
    -------
    rows : (W,) intp

    Notes
    -----
    ``a.argmax(axis=0)`` walks a strided axis and is ~4x slower than a summing pass. Instead take
    block maxima over ``ARGMAX_BLOCK`` rows (contiguous reductions), find the first block holding
    the column maximum, and argmax only inside that block. Ties resolve to the smallest row, as in
    ``argmax``.
    """
    h, w = a.shape
    b = ARGMAX_BLOCK
    if h <= 2 * b:
        return a.argmax(axis=0)
    n_full = h // b
    blocks = a[: n_full * b].reshape(n_full, b, w).max(axis=1)
    if n_full * b < h:
        blocks = np.vstack([blocks, a[n_full * b :].max(axis=0, keepdims=True)])
    first_block = blocks.argmax(axis=0)
    idx = first_block[None, :] * b + np.arange(b)[:, None]
    np.minimum(idx, h - 1, out=idx)  # last partial block: repeats of row h-1 after it are harmless
    cols = np.arange(w)
    if a.flags.c_contiguous:
        inner = a.reshape(-1).take(idx * w + cols[None, :])
    else:
        inner = a[idx, cols[None, :]]
    return idx[inner.argmax(axis=0), cols]


def column_background(a: np.ndarray) -> np.ndarray:
    """Per-column background (counts): median of every ``BACKGROUND_STRIDE``-th row. (W,) float64."""
    return np.median(a[::BACKGROUND_STRIDE].astype(np.float64), axis=0)


def candidate_mask(a: np.ndarray, threshold: float, min_separation: int) -> np.ndarray:
    """Candidate peaks: (H, W) bool.

    A candidate is a sample that equals the maximum over ``+-min_separation`` rows, is strictly
    above the sample before it (so a clipped plateau yields one candidate, at its first row), and
    exceeds the column background by more than ``threshold`` counts.
    """
    from scipy import ndimage  # lazy: ~0.45 s to import, not needed on every path

    if min_separation < 1:
        raise ValueError(f"min_separation must be >= 1, got {min_separation}")
    window_max = ndimage.maximum_filter1d(a, size=2 * min_separation + 1, axis=0, mode="nearest")
    rising = np.ones(a.shape, dtype=bool)
    rising[1:] = a[1:] > a[:-1]
    level = column_background(a) + threshold
    return (a == window_max) & rising & (a > level[None, :])


def link_segments(cand: np.ndarray, max_jump: int, max_gap: int) -> np.ndarray:
    """Length (in columns) of the segment each candidate belongs to; (H, W) int, 0 off candidates.

    Linking is done by labelling the candidates after dilating each by a rectangle of half-size
    ``(max_jump // 2, max_gap // 2)``: two dilated candidates touch when their rows differ by at
    most ``2 * (max_jump // 2) + 1`` and their columns by at most ``2 * (max_gap // 2) + 1``.
    """
    from scipy import ndimage  # lazy: ~0.45 s to import, not needed on every path

    jh, gh = max(int(max_jump) // 2, 0), max(int(max_gap) // 2, 0)
    grown = ndimage.maximum_filter(cand.view(np.uint8), size=(2 * jh + 1, 2 * gh + 1), mode="constant")
    labels, n = ndimage.label(grown, structure=np.ones((3, 3), dtype=bool))
    cand_labels = labels[cand]
    # Segment length = number of distinct columns among its candidates.
    cols = np.nonzero(cand)[1]
    pairs = np.unique(cand_labels.astype(np.int64) * cand.shape[1] + cols)
    lengths = np.bincount(pairs // cand.shape[1], minlength=n + 1)
    out = np.zeros(cand.shape, dtype=np.int64)
    out[cand] = lengths[cand_labels]
    return out


def choose_by_segment(
    a: np.ndarray, cand: np.ndarray, segment_length: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the candidate of the longest segment (ties: brightest). Returns (rows, found)."""
    af = a.astype(np.float64)
    top = float(af.max()) if af.size else 0.0
    score = np.where(cand, segment_length + 0.5 * af / (abs(top) + 1.0) + 0.25, -1.0)
    rows = score.argmax(axis=0)
    return rows, cand.any(axis=0)


def select_peaks(
    a: np.ndarray,
    policy: str = "brightest",
    *,
    threshold: float = 0.0,
    min_separation: int = 3,
    max_jump: int = 3,
    max_gap: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Integer peak row of every column under a multi-peak policy.

    Parameters
    ----------
    a : (H, W) array
        Search region (ROI rows).
    policy : {'brightest', 'first', 'last', 'continuity'}
    threshold : float
        Candidate strength above the column background (counts); not used by ``brightest``
        (the extractor thresholds its chosen peak against the local background).
    min_separation : int
        Candidates closer than this (px) are one peak.
    max_jump, max_gap : int
        ``continuity`` linking tolerances: row jump (px) and skipped columns.

    Returns
    -------
    rows : (W,) intp
        ROI row of the chosen peak (0 where none).
    found : (W,) bool
        False where the column has no candidate.
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    if policy == "brightest":
        from extractors import kernels  # compiled argmax when numba is installed

        return kernels.column_argmax(a), np.ones(a.shape[1], dtype=bool)
    cand = candidate_mask(a, threshold, min_separation)
    found = cand.any(axis=0)
    if policy == "first":
        rows = cand.argmax(axis=0)
    elif policy == "last":
        rows = a.shape[0] - 1 - cand[::-1].argmax(axis=0)
    else:
        rows, found = choose_by_segment(a, cand, link_segments(cand, max_jump, max_gap))
    return np.where(found, rows, 0).astype(np.intp), found

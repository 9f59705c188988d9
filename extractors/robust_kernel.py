"""``robust``'s peak selection in one compiled pass (numba): smoothing, candidates, linking, choice.

The numpy form (:meth:`extractors.robust.RobustStripe.select_numpy`) smooths the whole frame,
filters it, labels a dilated candidate image and scores every pixel: ~25 ms a 640 x 480 frame.
This kernel gives the same answer while touching most pixels once:

1. one row-major pass keeps per-column maxima over blocks of ``BLOCK`` rows and smooths only the
   rows the background median samples (every ``peaks.BACKGROUND_STRIDE``-th); the medians of all
   columns come from row-major bisection passes over those samples (vectorised across columns);
2. per column, the level ``median + threshold`` rules out every block whose raw maximum is below it
   (a smoothed sample is a convex combination of raw samples, so it cannot exceed their maximum
   by more than rounding, bounded by ``MARGIN``); the column is smoothed only around the remaining
   blocks, where candidates are searched;
3. candidates are linked by union-find (the dilate-and-label rule of
   :func:`extractors.peaks.link_segments`: rows within ``2 (max_jump // 2) + 1``, columns within
   ``2 (max_gap // 2) + 1``), segment lengths counted in distinct columns, and each column's
   candidate chosen by the policy with the same score as :func:`extractors.peaks.choose_by_segment`.

Smoothing repeats :func:`scipy.ndimage.gaussian_filter1d`'s arithmetic (its weights, edge rows
repeated, ``x0 w0 + sum_j (x_-j + x_j) w_j`` in the same order), so the smoothed values, and hence
every comparison, are bit-identical (tested against the numpy form).
"""

from __future__ import annotations

import numpy as np

from extractors.kernels import HAVE_NUMBA, numba
from extractors.peaks import BACKGROUND_STRIDE

#: Rows per block of the block maxima that rule rows out of the candidate search.
BLOCK = 16
#: Relative bound on the rounding of a smoothed sample (~20 ulp for 9-25 taps; 1e-9 is safe).
MARGIN = 1e-9
#: Bisection passes of the column medians: the bracket shrinks 2^12-fold, a few samples stay inside.
MEDIAN_PASSES = 12
#: Columns per tile of the medians: 128 columns of 136 float64 samples (1088 rows) are ~140 kB.
MEDIAN_TILE = 128
#: Samples left inside a bracket that are ranked directly (quadratic); more are quickselected.
INSIDE_MAX = 32
#: Policy codes of the kernel.
POLICY_CODES = {"continuity": 0, "first": 1, "last": 2, "brightest": 3}


def smoothing_weights(sigma: float) -> np.ndarray:
    """(2R+1,) float64 weights of ``scipy.ndimage.gaussian_filter1d(x, sigma)`` (default truncate),
    read off the filter's response to a unit impulse (exact: each output is one weight times 1)."""
    from scipy import ndimage

    if sigma == 0:
        return np.ones(1)
    radius = int(4.0 * float(sigma) + 0.5)
    impulse = np.zeros(2 * radius + 1)
    impulse[radius] = 1.0
    return ndimage.gaussian_filter1d(impulse, float(sigma), mode="constant")[::-1].copy()


if HAVE_NUMBA:

    @numba.njit(cache=True, nogil=True)
    def _smooth_range(a, c, lo, hi, wts, radius, raw, out):  # pragma: no cover - compiled
        # out[lo..hi] = column c smoothed as gaussian_filter1d does it (edge rows repeated):
        # x0 w0, then + (x_-j + x_j) w_j for j = R..1, in that order (bit-identical sums).
        h = a.shape[0]
        base = lo - radius
        for r in range(base, hi + radius + 1):
            raw[r - base] = a[min(max(r, 0), h - 1), c]
        for r in range(lo, hi + 1):
            out[r] = raw[r - base] * wts[radius]
        for j in range(radius, 0, -1):
            wj = wts[radius - j]
            for r in range(lo, hi + 1):
                out[r] += (raw[r - base - j] + raw[r - base + j]) * wj

    @numba.njit(cache=True, nogil=True)
    def _median(buf, n):  # pragma: no cover - compiled
        # np.median of buf[:n] (reordered in place): quickselect of the middle order statistic(s).
        k = n // 2
        lo, hi = 0, n - 1
        while lo < hi:
            pivot = buf[(lo + hi) // 2]
            i, j = lo, hi
            while i <= j:
                while buf[i] < pivot:
                    i += 1
                while buf[j] > pivot:
                    j -= 1
                if i <= j:
                    buf[i], buf[j] = buf[j], buf[i]
                    i += 1
                    j -= 1
            if k <= j:
                hi = j
            elif k >= i:
                lo = i
            else:
                break
        upper = buf[k]
        if n % 2 == 1:
            return upper
        lower = buf[0]
        for i in range(1, k):
            lower = max(lower, buf[i])
        return (lower + upper) / 2.0

    @numba.njit(cache=True, nogil=True)
    def _column_medians(samples, w, passes):  # pragma: no cover - compiled
        # np.median of every column of the tiled samples (tiles, n, MEDIAN_TILE) of a W-column
        # frame; each tile is contiguous and stays in cache across the passes (a 2048-wide
        # frame's samples are ~2 MB).
        out = np.empty(w)
        for t in range(samples.shape[0]):
            c0 = t * MEDIAN_TILE
            c1 = min(c0 + MEDIAN_TILE, w)
            out[c0:c1] = _tile_medians(samples[t], passes)[: c1 - c0]
        return out

    @numba.njit(cache=True, nogil=True)
    def _tile_medians(samples, passes):  # pragma: no cover - compiled
        # All columns at once: bisect a bracket [lo, hi] per column with row-major counting
        # passes (they vectorise across columns), keeping #(x < lo) <= ka and #(x <= hi) > kb for
        # the middle order statistics ka, kb; then rank the few samples left inside without
        # branches, or quickselect if too many.
        n, w = samples.shape
        kb = n // 2
        ka = kb - 1 if n % 2 == 0 else kb
        lo = samples[0].copy()
        hi = samples[0].copy()
        for s in range(1, n):
            row = samples[s]
            for c in range(w):
                lo[c] = min(lo[c], row[c])
                hi[c] = max(hi[c], row[c])
        mid = np.empty(w)
        cnt = np.zeros(w, dtype=np.int64)
        for _ in range(passes):
            for c in range(w):
                mid[c] = 0.5 * (lo[c] + hi[c])
                cnt[c] = 0
            for s in range(n):
                row = samples[s]
                for c in range(w):
                    cnt[c] += row[c] < mid[c]
            for c in range(w):
                if cnt[c] <= ka:
                    lo[c] = mid[c]
                elif cnt[c] > kb:
                    hi[c] = mid[c]
                # else the two middle samples straddle mid: the bracket stays as it is.
        # Row-major again: count the samples below each bracket and copy those inside to the
        # column's slots (branch-free; a column with more than INSIDE_MAX inside is quickselected).
        below = np.zeros(w, dtype=np.int64)
        inside = np.zeros(w, dtype=np.int64)
        kept = np.empty((w, INSIDE_MAX + 1))
        for s in range(n):
            row = samples[s]
            for c in range(w):
                v = row[c]
                below[c] += v < lo[c]
                kept[c, min(inside[c], INSIDE_MAX)] = v
                inside[c] += (v >= lo[c]) & (v <= hi[c])
        out = np.empty(w)
        buf = np.empty(n)
        for c in range(w):
            m = inside[c]
            if m <= INSIDE_MAX:
                a = b = 0.0
                for i in range(m):
                    v = kept[c, i]
                    rank = below[c]
                    for j in range(m):
                        u = kept[c, j]
                        rank += (u < v) | ((u == v) & (j < i))
                    a = v if rank == ka else a
                    b = v if rank == kb else b
                out[c] = (a + b) / 2.0
            else:  # e.g. a flat column
                for s in range(n):
                    buf[s] = samples[s, c]
                out[c] = _median(buf, n)
        return out

    @numba.njit(cache=True, nogil=True)
    def _find(parent, i):  # pragma: no cover - compiled
        # Union-find root with path halving.
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    @numba.njit(cache=True, nogil=True)
    def _robust_kernel(a, wts, threshold, sep, max_jump, max_gap, min_segment, policy):  # pragma: no cover
        h, w = a.shape
        radius = (wts.size - 1) // 2
        block = BLOCK
        nb = (h + block - 1) // block
        stride = BACKGROUND_STRIDE
        ns = (h + stride - 1) // stride

        # 1. Row-major pass: block maxima, frame extremes, the smoothed background samples.
        bmax = np.empty((nb, w), dtype=a.dtype)
        lo_v = a[0].copy()
        for r in range(h):
            row = a[r]
            bm = bmax[r // block]
            if r % block == 0:
                bm[:] = row
            for c in range(w):  # 1-D rows: these loops vectorise
                bm[c] = max(bm[c], row[c])
                lo_v[c] = min(lo_v[c], row[c])
        big = 0.0  # largest |sample|: scales the rounding bound
        for c in range(w):
            big = max(big, abs(np.float64(lo_v[c])))
            for b in range(nb):
                big = max(big, abs(np.float64(bmax[b, c])))
        # The samples in tiles of MEDIAN_TILE columns; padding columns hold distinct values so
        # that their (unused) medians cost no more than a real column's.
        tile = MEDIAN_TILE
        nt = (w + tile - 1) // tile
        samples = np.empty((nt, ns, tile))
        for s in range(ns):
            for c in range(w - (nt - 1) * tile, tile):
                samples[nt - 1, s, c] = s
        acc = np.empty(w)
        for s in range(ns):
            r = s * stride
            row = a[r]
            for c in range(w):
                acc[c] = row[c] * wts[radius]
            for j in range(radius, 0, -1):
                above, below, wj = a[max(r - j, 0)], a[min(r + j, h - 1)], wts[radius - j]
                for c in range(w):
                    acc[c] += (np.float64(above[c]) + np.float64(below[c])) * wj
            for t in range(nt):
                c0 = t * tile
                samples[t, s, : min(tile, w - c0)] = acc[c0 : c0 + tile]

        # 2. Per column: level, candidate zones, smoothed rows there, candidates.
        src = np.empty(h)
        raw = np.empty(h + 2 * radius + 2 * (radius + sep + 1))
        cap = max(4 * w, 256)
        cand_row = np.empty(cap, dtype=np.int64)
        cand_val = np.empty(cap)
        col_start = np.zeros(w + 1, dtype=np.int64)
        n = 0
        top = -np.inf
        bound = np.full(w, -np.inf)  # raw maximum of the blocks left out, per column
        slack = np.empty(w)
        reach = radius + sep + 1
        medians = _column_medians(samples, w, MEDIAN_PASSES)
        for c in range(w):
            col_start[c] = n
            med = medians[c]
            level = med + threshold
            slack[c] = MARGIN * (big + abs(level))
            cut = level - slack[c]
            searched = -1  # last row searched for candidates (zones of nearby blocks overlap)
            b = 0
            while b < nb:
                if not np.float64(bmax[b, c]) > cut:
                    bound[c] = max(bound[c], np.float64(bmax[b, c]))
                    b += 1
                    continue
                b1 = b
                while b1 + 1 < nb and np.float64(bmax[b1 + 1, c]) > cut:
                    b1 += 1
                zl = max(b * block - radius, 0)
                zh = min((b1 + 1) * block - 1 + radius, h - 1)
                lo, hi = max(zl - reach, 0), min(zh + reach, h - 1)
                _smooth_range(a, c, lo, hi, wts, radius, raw, src)
                for r in range(lo, hi + 1):
                    top = max(top, src[r])
                for r in range(max(zl, searched + 1), zh + 1):
                    v = src[r]
                    if not v > level:
                        continue
                    if r > 0 and not v > src[r - 1]:
                        continue
                    peak = True
                    for q in range(max(r - sep, 0), min(r + sep, h - 1) + 1):
                        if src[q] > v:
                            peak = False
                            break
                    if not peak:
                        continue
                    if n == cap:  # grow the candidate lists
                        cap *= 2
                        new_row = np.empty(cap, dtype=np.int64)
                        new_val = np.empty(cap)
                        new_row[:n] = cand_row[:n]
                        new_val[:n] = cand_val[:n]
                        cand_row, cand_val = new_row, new_val
                    cand_row[n] = r
                    cand_val[n] = v
                    n += 1
                searched = zh
                b = b1 + 1
        col_start[w] = n

        rows = np.zeros(w, dtype=np.int64)
        found = np.zeros(w, dtype=np.bool_)
        if n == 0:
            return rows, found
        # The score's scale is the maximum of the whole smoothed frame: smooth the columns whose
        # left-out rows might hold it.
        for c in range(w):
            if bound[c] + slack[c] >= top:
                _smooth_range(a, c, 0, h - 1, wts, radius, raw, src)
                for r in range(h):
                    top = max(top, src[r])

        # 3. Union-find linking (row and column reach of the dilated candidates), lengths, choice.
        dr = 2 * (max_jump // 2) + 1
        dc = 2 * (max_gap // 2) + 1
        parent = np.arange(n)
        for c in range(w):
            for i in range(col_start[c], col_start[c + 1]):
                for cc in range(max(c - dc, 0), c + 1):
                    end = col_start[cc + 1] if cc < c else i
                    for j in range(col_start[cc], end):
                        if abs(cand_row[i] - cand_row[j]) <= dr:
                            ri = _find(parent, i)
                            rj = _find(parent, j)
                            if ri != rj:
                                parent[max(ri, rj)] = min(ri, rj)
        root = np.empty(n, dtype=np.int64)
        for i in range(n):
            root[i] = _find(parent, i)
        length = np.zeros(n, dtype=np.int64)
        last_col = np.full(n, -1, dtype=np.int64)
        for c in range(w):
            for i in range(col_start[c], col_start[c + 1]):
                if last_col[root[i]] != c:
                    last_col[root[i]] = c
                    length[root[i]] += 1
        scale = abs(top) + 1.0
        for c in range(w):
            best = -np.inf
            for i in range(col_start[c], col_start[c + 1]):
                seg = length[root[i]]
                if seg < min_segment:
                    continue
                if policy == 0:
                    score = np.float64(seg) + 0.5 * cand_val[i] / scale + 0.25
                elif policy == 1:
                    score = -np.float64(cand_row[i])
                elif policy == 2:
                    score = np.float64(cand_row[i])
                else:
                    score = cand_val[i]
                if not found[c] or score > best:
                    best = score
                    rows[c] = cand_row[i]
                    found[c] = True
        return rows, found


def robust_select(
    sub: np.ndarray,
    sigma: float,
    threshold: float,
    min_separation: int,
    max_jump: int,
    max_gap: int,
    min_segment: int,
    policy: str,
) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, found)`` (W,) of :meth:`extractors.robust.RobustStripe.select_numpy` on the raw
    ``sub`` (H, W), compiled. Only called when :data:`extractors.kernels.HAVE_NUMBA`."""
    if min_separation < 1:
        raise ValueError(f"min_separation must be >= 1, got {min_separation}")
    rows, found = _robust_kernel(
        np.ascontiguousarray(sub),
        smoothing_weights(sigma),
        float(threshold),
        int(min_separation),
        int(max_jump),
        int(max_gap),
        int(min_segment),
        POLICY_CODES[policy],
    )
    return rows.astype(np.intp, copy=False), found

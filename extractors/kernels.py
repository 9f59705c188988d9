"""Hot loops shared by the built-ins: column argmax, the band gather, the cog and Gaussian fits.

Argmax and gather are single passes over memory. numpy cannot express "argmax along a strided
axis" or "gather a band, convert, average its ends" without several passes and temporaries (the
numpy fallback costs ~0.45 ms more per 640 x 480 uint8 frame than compiled), so they are
compiled with numba when it is installed (``cache=True``: compiled once per machine, ~1 s,
then loaded from the cache).
The two fits fuse the extractors' numpy estimates into one pass per column (~60 numpy calls on
small (K, W) arrays cost more than the data). Without numba the numpy versions are used; both
give the same results (identical columns, rows within 1e-9 px; tested).
"""

from __future__ import annotations

import numpy as np

try:  # numba is an optional accelerator, not a requirement.
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None

HAVE_NUMBA = numba is not None


def column_argmax_numpy(a: np.ndarray) -> np.ndarray:
    """(W,) intp row of the first maximum of each column of ``a`` (H, W); numpy implementation."""
    from extractors.peaks import column_argmax

    return column_argmax(a)


def gather_band_numpy(
    sub: np.ndarray, centre: np.ndarray, reach: int, half_width: int, background_rows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(values, valid, background)`` of the band ``centre + (-reach .. reach)``; numpy implementation.

    See :func:`extractors.columns.gather_rows` and :func:`extractors.columns.local_background`.
    """
    from extractors.columns import gather_rows, local_background

    values, valid = gather_rows(sub, centre, np.arange(-reach, reach + 1))
    return values, valid, local_background(values, valid, reach, half_width, background_rows)


if HAVE_NUMBA:

    @numba.njit(cache=True, nogil=True)
    def _argmax_kernel(a):  # pragma: no cover - compiled
        h, w = a.shape
        best = a[0].copy()  # native dtype: uint8 compares vectorise 16-32 wide
        idx = np.zeros(w, dtype=np.int32)
        for r in range(1, h):
            for c in range(w):
                v = a[r, c]
                # Branch-free update vectorises; strict '>' keeps the first maximum.
                gt = v > best[c]
                best[c] = v if gt else best[c]
                idx[c] = r if gt else idx[c]
        return idx

    @numba.njit(cache=True, nogil=True)
    def _argmax_unsigned_kernel(a, block, zero, one):  # pragma: no cover - compiled
        # _argmax_kernel for unsigned integer frames, 20x faster where the CPU lacks AVX-512
        # (measured on AVX2: 0.49 -> 0.023 ms a 480 x 640 uint8 frame): rows go in blocks of
        # ``block`` (256 for uint8), so the row-in-block index has the frame's own type, and the
        # update is an and/or blend of same-width integers, which vectorises everywhere.
        h, w = a.shape
        best = a[0].copy()
        idx = np.zeros(w, dtype=np.int32)
        local_best = np.empty(w, dtype=a.dtype)
        local_idx = np.empty(w, dtype=a.dtype)
        for r0 in range(0, h, block):
            local_best[:] = a[r0]
            local_idx[:] = zero
            rr = zero
            for r in range(r0 + 1, min(r0 + block, h)):
                rr += one
                row = a[r]
                for c in range(w):
                    v, b = row[c], local_best[c]
                    mask = zero - (one if v > b else zero)  # all ones where v is a new maximum
                    local_best[c] = max(v, b)
                    local_idx[c] = (rr & mask) | (local_idx[c] & ~mask)
            for c in range(w):  # strict '>': an earlier block keeps a tie (the first maximum)
                if r0 == 0 or local_best[c] > best[c]:
                    best[c] = local_best[c]
                    idx[c] = r0 + np.int32(local_idx[c])
        return idx

    @numba.njit(cache=True, nogil=True)
    def _peak_plateau_kernel(a, centre, max_run, to_plateau):  # pragma: no cover - compiled
        h, w = a.shape
        peak_value = np.empty(w, dtype=np.float64)
        plateau_mid = np.empty(w, dtype=np.float64)
        moved = np.empty(w, dtype=np.int64)
        for c in range(w):
            p = centre[c]
            v = a[p, c]
            n = 1
            while n < max_run and p + n < h and a[p + n, c] == v:
                n += 1
            peak_value[c] = v
            plateau_mid[c] = p + (n - 1) / 2.0
            moved[c] = p + (n - 1) // 2 if to_plateau else p
        return peak_value, plateau_mid, moved

    @numba.njit(cache=True, nogil=True)
    def _finish_kernel(
        found, peak_value, background, threshold, lo, centre, offset, height, peak, width, saturated
    ):  # pragma: no cover - compiled
        w = offset.shape[0]
        rows = np.empty(w, dtype=np.float64)
        peak_out = np.empty(w, dtype=np.float64)
        width_out = np.empty(width.shape[0], dtype=np.float64)
        saturated_out = np.empty(w, dtype=np.bool_)
        for c in range(w):
            r = np.nan
            if found[c] and peak_value[c] - background[c] > threshold:
                r = (lo + centre[c]) + offset[c]
            ok = r >= -0.5 and r <= height - 0.5  # False for NaN
            rows[c] = r if ok else np.nan
            peak_out[c] = peak[c] if ok else np.nan
            if width.shape[0]:
                width_out[c] = width[c] if ok else np.nan
            saturated_out[c] = saturated[c] and ok
        return rows, peak_out, width_out, saturated_out

    @numba.njit(cache=True, nogil=True)
    def _band_kernel(a, centre, reach, half_width, background_rows):  # pragma: no cover - compiled
        h, w = a.shape
        k = 2 * reach + 1
        background = np.empty(w, dtype=np.float64)
        inside = True  # the common case: every band inside the frame, no per-sample test
        for c in range(w):
            inside &= (centre[c] >= reach) & (centre[c] + reach < h)
        if inside:
            values = np.empty((k, w), dtype=np.float64)
            valid = np.ones((k, w), dtype=np.bool_)
            top = centre - reach
            for j in range(k):
                vj = values[j]
                for c in range(w):
                    vj[c] = a[top[c] + j, c]
        else:
            values = np.zeros((k, w), dtype=np.float64)
            valid = np.zeros((k, w), dtype=np.bool_)
            for j in range(k):
                for c in range(w):
                    r = centre[c] + j - reach
                    if 0 <= r < h:
                        values[j, c] = a[r, c]
                        valid[j, c] = True
        lo_start = max(reach - half_width - background_rows, 0)
        lo_end = max(reach - half_width, 0)
        hi_start = reach + half_width + 1
        hi_end = min(hi_start + background_rows, k)
        # Rows outer, columns inner (vectorises; each column still sums its rows in order).
        s_lo = np.zeros(w)
        n_lo = np.zeros(w, dtype=np.int64)
        s_hi = np.zeros(w)
        n_hi = np.zeros(w, dtype=np.int64)
        for j in range(lo_start, lo_end):
            for c in range(w):
                s_lo[c] += values[j, c]  # 0 where invalid
                n_lo[c] += valid[j, c]
        for j in range(hi_start, hi_end):
            for c in range(w):
                s_hi[c] += values[j, c]
                n_hi[c] += valid[j, c]
        for c in range(w):
            m_lo = s_lo[c] / n_lo[c] if n_lo[c] > 0 else np.inf
            m_hi = s_hi[c] / n_hi[c] if n_hi[c] > 0 else np.inf
            b = min(m_lo, m_hi)
            if b == np.inf:
                b = np.inf
                for j in range(k):
                    if valid[j, c] and values[j, c] < b:
                        b = values[j, c]
            background[c] = b
        return values, valid, background

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _cog_kernel(vals, valid, offs, background):  # pragma: no cover - compiled
        # Rows outer, columns inner: the per-column sums vectorise across columns and still add
        # each column's samples in row order.
        k_n, w = vals.shape
        s0 = np.zeros(w)
        s1 = np.zeros(w)
        s2 = np.zeros(w)
        for j in range(k_n):
            k = offs[j]
            for c in range(w):
                y = max(vals[j, c] - background[c], 0.0) if valid[j, c] else 0.0
                s0[c] += y
                s1[c] += y * k
                s2[c] += y * k * k
        mean = np.empty(w)
        width = np.empty(w)
        for c in range(w):
            m = s1[c] / s0[c]
            var = s2[c] / s0[c] - m * m
            mean[c] = m if s0[c] > 0 else np.nan
            width[c] = np.sqrt(max(var, 0.0)) if var == var else np.nan
        return mean, width

    @numba.njit(cache=True, nogil=True)
    def _diff_median_kernel(a, step, rows, bins):  # pragma: no cover - compiled
        # Middle order statistic (index n // 2) of |a[r, c + 1] - a[r, c]| over the sampled rows,
        # by counting: integer differences lie in 0 .. bins - 1.
        h, w = a.shape
        counts = np.zeros(bins, dtype=np.int64)
        n = 0
        for i in range(min(rows, (h + step - 1) // step)):
            row = a[i * step]
            for c in range(w - 1):
                x, y = np.int64(row[c + 1]), np.int64(row[c])
                counts[x - y if x >= y else y - x] += 1
                n += 1
        half = n // 2
        seen = 0
        for v in range(bins):
            seen += counts[v]
            if seen > half:
                return v
        return 0

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _gaussian_kernel(
        vals, valid, offs, background, peak_value, saturation, floor, half_width
    ):  # pragma: no cover
        k_n, w = vals.shape
        offset = np.full(w, np.nan)
        sigma = np.full(w, np.nan)
        peak = np.full(w, np.nan)
        saturated = np.zeros(w, dtype=np.bool_)
        for c in range(w):
            bg = background[c]
            height = max(peak_value[c] - bg, 0.0)
            s0 = s1 = s2 = s3 = s4 = t0 = t1 = t2 = 0.0
            n = 0
            for j in range(k_n):
                v = vals[j, c]
                if not valid[j, c]:
                    continue
                if v >= saturation:
                    saturated[c] = True
                    continue
                y = v - bg
                if not (y > floor * height and y > 0):
                    continue
                k = offs[j]
                wt = y * y
                ly = np.log(y)
                s0 += wt
                s1 += wt * k
                s2 += wt * k * k
                s3 += wt * k * k * k
                s4 += wt * k * k * k * k
                t0 += wt * ly
                t1 += wt * ly * k
                t2 += wt * ly * k * k
                n += 1
            det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s2 * s3) + s2 * (s1 * s3 - s2 * s2)
            a0 = (t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)) / det
            a1 = (s0 * (t1 * s4 - s3 * t2) - t0 * (s1 * s4 - s2 * s3) + s2 * (s1 * t2 - t1 * s2)) / det
            a2 = (s0 * (s2 * t2 - t1 * s3) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2)) / det
            off = -a1 / (2.0 * a2)
            if n >= 3 and a2 < 0 and abs(off) <= half_width and det != 0:
                offset[c] = off
                sigma[c] = np.sqrt(-1.0 / (2.0 * a2))
                peak[c] = bg + np.exp(a0 - a1 * a1 / (4.0 * a2))
        return offset, sigma, peak, saturated


def cog_moments(vals, valid, offs, background):
    """Centre of gravity of the background-subtracted window, per column, compiled (numba).

    The fused form of :meth:`extractors.cog.CentreOfGravity.estimate`'s numpy path (one pass,
    no (K, W) temporaries); returns ``(offset, width)`` (W,) px, NaN where the window holds no
    signal. Only called when :data:`HAVE_NUMBA`.
    """
    return _cog_kernel(
        np.ascontiguousarray(vals, dtype=np.float64),
        np.ascontiguousarray(valid),
        offs.astype(np.float64),
        np.ascontiguousarray(background, dtype=np.float64),
    )


def gaussian_fit(vals, valid, offs, background, peak_value, saturation, floor, half_width):
    """Weighted log-parabola fit per column, compiled (numba): the fused form of
    :meth:`extractors.gaussian.GaussianFit.estimate`'s numpy path. Returns ``(offset, sigma, peak,
    saturated)`` (W,), NaN where the fit is rejected. Only called when :data:`HAVE_NUMBA`."""
    return _gaussian_kernel(
        np.ascontiguousarray(vals, dtype=np.float64),
        np.ascontiguousarray(valid),
        offs.astype(np.float64),
        np.ascontiguousarray(background, dtype=np.float64),
        np.ascontiguousarray(peak_value, dtype=np.float64),
        float(saturation),
        float(floor),
        float(half_width),
    )


def diff_median(a: np.ndarray, step: int, rows: int) -> float | None:
    """Median (element ``n // 2`` in order) of the absolute horizontal differences of ``rows``
    rows of ``a`` (H, W) taken every ``step``-th row, as :func:`extractors.columns.estimate_noise_sigma`
    computes it with numpy; compiled, for uint8 and uint16 frames only (None otherwise)."""
    if not HAVE_NUMBA or a.dtype not in (np.uint8, np.uint16) or a.shape[1] < 2:
        return None
    return float(_diff_median_kernel(a, int(step), int(rows), 1 << (8 * a.dtype.itemsize)))


def column_argmax(a: np.ndarray) -> np.ndarray:
    """(W,) intp row of the first maximum of each column of ``a`` (H, W)."""
    if HAVE_NUMBA and a.shape[0] > 0:
        if a.dtype.kind == "u" and a.dtype.itemsize <= 2:
            t = a.dtype.type
            block = 1 << (8 * a.dtype.itemsize)  # the rows a block's index type can count
            return _argmax_unsigned_kernel(a, block, t(0), t(1)).astype(np.intp, copy=False)
        return _argmax_kernel(a).astype(np.intp, copy=False)
    return column_argmax_numpy(a)


def peak_plateau(
    sub: np.ndarray, centre: np.ndarray, max_run: int, to_plateau: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each column's peak value and clipped plateau, in one pass.

    Returns
    -------
    peak_value : (W,) float64
        ``sub[centre[c], c]`` (counts).
    plateau_mid : (W,) float64
        Middle of the run of samples equal to the peak from ``centre`` down (at most
        ``max_run``), ROI rows; = ``centre`` unless the column is clipped.
    centre : (W,) intp
        Moved to that run's middle (rounded down) when ``to_plateau``, else as given.
    """
    if HAVE_NUMBA:
        peak_value, plateau_mid, moved = _peak_plateau_kernel(
            sub, centre.astype(np.int64, copy=False), max_run, bool(to_plateau)
        )
        return peak_value, plateau_mid, moved.astype(np.intp, copy=False)
    from extractors.columns import plateau_runs as numpy_runs

    peak_raw = sub[centre, np.arange(sub.shape[1])]
    run = numpy_runs(sub, centre, peak_raw, max_run)
    plateau_mid = centre + (run - 1) / 2.0
    if to_plateau:
        centre = centre + (run - 1) // 2
    return peak_raw.astype(np.float64), plateau_mid, centre


def finish_columns(
    found: np.ndarray,
    peak_value: np.ndarray,
    background: np.ndarray,
    threshold: float,
    lo: int,
    centre: np.ndarray,
    offset: np.ndarray,
    height: int,
    peak: np.ndarray,
    width: np.ndarray | None,
    saturated: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """A column extractor's result in image rows, in one pass.

    A column keeps its row ``lo + centre + offset`` when its peak was found and stands more than
    ``threshold`` counts above ``background``, and the row lies in ``[-0.5, height - 0.5]``; every
    other column is NaN in ``rows``, ``peak`` and ``width`` and not ``saturated``.

    Returns
    -------
    rows, peak : (W,) float64 (px, counts); width : (W,) float64 px or None (as given);
    saturated : (W,) bool
    """
    if HAVE_NUMBA:
        rows, peak, width_out, saturated = _finish_kernel(
            np.ascontiguousarray(found, dtype=np.bool_),
            np.ascontiguousarray(peak_value, dtype=np.float64),
            np.ascontiguousarray(background, dtype=np.float64),
            float(threshold),
            int(lo),
            centre.astype(np.int64, copy=False),
            np.ascontiguousarray(offset, dtype=np.float64),
            int(height),
            np.ascontiguousarray(peak, dtype=np.float64),
            np.empty(0) if width is None else np.ascontiguousarray(width, dtype=np.float64),
            np.ascontiguousarray(saturated, dtype=np.bool_),
        )
        return rows, peak, None if width is None else width_out, saturated
    strong = found & (peak_value - background > threshold)
    rows = np.where(strong, lo + centre + offset, np.nan)
    bad = ~((rows >= -0.5) & (rows <= height - 0.5))
    rows[bad] = np.nan
    ok = ~bad
    peak = np.where(ok, peak, np.nan)
    if width is not None:
        width = np.where(ok, width, np.nan)
    return rows, peak, width, saturated & ok


def gather_band(
    sub: np.ndarray, centre: np.ndarray, reach: int, half_width: int, background_rows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Band samples around ``centre`` and the local background.

    Returns
    -------
    values : (2 reach + 1, W) float64
        ``sub[centre + k, c]`` for ``k = -reach .. reach``; 0 outside the ROI.
    valid : (2 reach + 1, W) bool
        False outside the ROI.
    background : (W,) float64
        Lower of the means of the ``background_rows`` rows beyond ``+-half_width``; band minimum if
        neither side has a valid row.
    """
    if HAVE_NUMBA:
        return _band_kernel(sub, centre.astype(np.int64, copy=False), reach, half_width, background_rows)
    return gather_band_numpy(sub, centre, reach, half_width, background_rows)

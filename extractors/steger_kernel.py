"""``steger``'s estimate in one compiled pass per column (numba): Newton line point and Hessian test.

The numpy form (:meth:`extractors.steger.Steger.estimate_numpy`) builds a dozen (K, W) kernel
and product arrays per Newton step and a (J, K', W) patch for the Hessian: ~3 ms a 640 x 480
frame, most of it temporaries. This kernel runs the same arithmetic column by column, with no
temporaries; results agree to summation order (rows within 1e-9 px; tested).
"""

from __future__ import annotations

import math

import numpy as np

from extractors.kernels import HAVE_NUMBA, numba

if HAVE_NUMBA:

    @numba.njit(cache=True, nogil=True, inline="always")
    def _gauss_start(d, s2):  # pragma: no cover - compiled
        # exp(-d^2 / (2 s2)) at distance d, and its ratio to the value at d - 1: the kernel at
        # d, d - 1, d - 2, ... is then two multiplications a tap (the ratio itself shrinks by
        # exp(-1 / s2) a tap), 23 exps a column and step fewer; rounding drifts ~1e-14 relative.
        return math.exp(-0.5 * d * d / s2), math.exp((2.0 * d - 1.0) / (2.0 * s2))

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def _steger_kernel(values, valid, background, centre, sigma, search, steps, check):  # pragma: no cover
        k_n, w = values.shape
        reach = (k_n - 1) // 2
        s2 = sigma * sigma
        norm = math.sqrt(2.0 * math.pi) * sigma
        offset = np.full(w, np.nan)
        width = np.full(w, np.nan)
        # y = (values - background) * valid, column-major so each column's band is contiguous.
        y = np.empty((w, k_n))
        for j in range(k_n):
            for c in range(w):
                y[c, j] = (values[j, c] - background[c]) * valid[j, c]
        radius = int(math.ceil(3.0 * sigma))
        n_taps = 2 * radius + 1
        g = np.empty(n_taps)
        g1 = np.empty(n_taps)
        g2 = np.empty(n_taps)
        for t in range(n_taps):
            d = float(t - radius)
            gt = math.exp(-0.5 * d * d / s2) / norm
            g[t] = gt
            g1[t] = -d / s2 * gt
            g2[t] = (d * d / (s2 * s2) - 1.0 / s2) * gt
        cos60 = math.cos(math.pi / 3.0)
        step = math.exp(-1.0 / s2)
        patch = np.empty((n_taps, n_taps))
        for c in range(w):
            yc = y[c]
            x = 0.0
            for _ in range(steps):
                r1 = 0.0
                r2 = 0.0
                d = x + reach
                e, q = _gauss_start(d, s2)
                for j in range(k_n):
                    gj = e / norm
                    r1 += yc[j] * (-d / s2 * gj)
                    r2 += yc[j] * ((d * d / (s2 * s2) - 1.0 / s2) * gj)
                    e *= q
                    q *= step
                    d -= 1.0
                x = x - (r1 / r2 if r2 < 0 else np.nan)
                x = min(max(x, -search - 0.5), search + 0.5) if x == x else x
            if x != x:
                continue
            r0 = 0.0
            r2 = 0.0
            d = x + reach
            e, q = _gauss_start(d, s2)
            for j in range(k_n):
                gj = e / norm
                r0 += yc[j] * gj
                r2 += yc[j] * ((d * d / (s2 * s2) - 1.0 / s2) * gj)
                e *= q
                q *= step
                d -= 1.0
            if not (r2 < 0 and abs(x) <= search):
                continue
            if check:
                # Hessian at the integer peak from the neighbours' bands (see Steger.hessian_line_test).
                for jc in range(n_taps):
                    nb = min(max(c + jc - radius, 0), w - 1)
                    shift = centre[c] - centre[nb]
                    for t in range(n_taps):
                        kk = reach + (t - radius) + shift
                        patch[jc, t] = y[nb, kk] if 0 <= kk < k_n else 0.0
                r_rr = 0.0
                r_cc = 0.0
                r_rc = 0.0
                for jc in range(n_taps):
                    for t in range(n_taps):
                        p = patch[jc, t]
                        r_rr += p * g[jc] * g2[t]
                        r_cc += p * g2[jc] * g[t]
                        r_rc += p * g1[jc] * g1[t]
                half_tr = 0.5 * (r_rr + r_cc)
                disc = math.hypot(0.5 * (r_rr - r_cc), r_rc)
                lam_a = half_tr - disc
                lam_b = half_tr + disc
                strongest = lam_a if abs(lam_a) >= abs(lam_b) else lam_b
                v1_row, v1_col = strongest - r_cc, r_rc
                v2_row, v2_col = r_rc, strongest - r_rr
                n1 = math.hypot(v1_row, v1_col)
                n2 = math.hypot(v2_row, v2_col)
                n_row, nrm = (v1_row, n1) if n1 >= n2 else (v2_row, n2)
                vertical = abs(n_row) / nrm if nrm > 0 else 0.0
                if not (strongest < 0 and vertical >= cos60):
                    continue
            offset[c] = x
            width[c] = math.sqrt(max(-r0 / r2 - s2, 0.0))
        return offset, width


def steger_estimate(band, sigma: float, search: float, steps: int, check: bool):
    """``(offset, width)`` (W,) px of :meth:`extractors.steger.Steger.estimate_numpy`, compiled.

    ``band`` is the :class:`extractors.columns.Band`; ``search`` the largest move from the
    maximum (px); ``steps`` the Newton steps; ``check`` applies the Hessian test. Only called
    when :data:`extractors.kernels.HAVE_NUMBA`.
    """
    return _steger_kernel(
        np.ascontiguousarray(band.values, dtype=np.float64),
        np.ascontiguousarray(band.valid),
        np.ascontiguousarray(band.background, dtype=np.float64),
        band.centre.astype(np.int64, copy=False),
        float(sigma),
        float(search),
        int(steps),
        bool(check),
    )

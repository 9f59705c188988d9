"""The physical limit of the row estimate: Cramér–Rao lower bounds of a laser line's centre.

Model of one image column (rows ``i``, pixel centres at integers): a pixel-integrated Gaussian
line on a flat background, in counts,

    mu_i = b + a * G_i(r0, c),    G_i = integral over [i - 1/2, i + 1/2] of exp(-(r - r0)^2 / (2 c^2)) dr

(``a`` amplitude of the continuous line, counts; ``r0`` centre, px; ``c`` Gaussian sigma, px;
``b`` background, counts). The per-pixel variance comes from the sensor model of
:mod:`bench.model.sensor`: Poisson electrons plus read noise, times gain², plus the ADC's quantisation
1/12 count², ``v_i = g^2 (mu_e,i + sigma_read^2) + 1/12`` with ``mu_e = (mu - black) / g``.

Fisher information ``F = J^T diag(1/v) J`` (``J`` the (N, 4) Jacobian of ``mu`` in
``(a, r0, c, b)``). This is exact for Poisson counts without read noise (there ``v = mu`` and the
Poisson Fisher information is ``(d mu)^2 / mu``) and for Gaussian noise of fixed variance; for the
mixture it is the usual Gaussian approximation, which leaves out the information a Gaussian with
mean-dependent variance would carry in its spread (a Poisson variable carries none of that).

Two bounds on the centre:

``estimated`` (the standard one)
    ``[F^-1]_{r0 r0}``: amplitude, width and background are unknown and estimated with the centre.
``known``
    ``1 / F_{r0 r0}``: the nuisance parameters are known. For a symmetric line ``r0`` is nearly
    orthogonal to the others, so the two are close; ``estimated >= known`` always.

Closed forms checked by the tests (dense sampling, ``c`` >> 1 px): Gaussian noise of variance
``sigma_n^2`` gives ``var(r0) >= 2 c sigma_n^2 / (sqrt(pi) a^2)`` (Hagen, Kupinski & Dereniak
2007, Appl. Opt. 46); pure Poisson with ``N`` photo-electrons in the line gives ``c^2 / N``.

Speckle sets a further limit that no extractor can average away in one frame (Dorsch, Häusler &
Herrmann 1994, Appl. Opt. 33): ``delta_z ~ C lambda / (2 pi sin u sin theta)`` with ``C`` the
speckle contrast, ``u`` the observation aperture half-angle and ``theta`` the triangulation angle;
on the sensor the same bound is ``C lambda / (2 pi sin u')`` with ``u'`` the image-side aperture
half-angle, see :func:`speckle_row_limit_px`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.special import ndtr

from bench.model import sensor as sensor_model

__all__ = [
    "NoiseModel",
    "fit_line",
    "fisher_matrix",
    "gaussian_noise_limit",
    "line_jacobian",
    "line_mean",
    "poisson_limit",
    "row_crlb",
    "speckle_depth_limit_mm",
    "speckle_row_limit_px",
]

_SQRT_2PI = math.sqrt(2.0 * math.pi)


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """Per-pixel noise of a count image.

    Attributes
    ----------
    gain : float
        Counts per electron (> 0).
    read_noise_e : float
        Read noise, electrons rms (>= 0).
    black_level : float
        Counts at zero electrons.
    quantisation : bool
        Add the ADC's uniform rounding variance 1/12 count².
    shot : bool
        Poisson shot noise on the electrons (False: read noise only, a fixed Gaussian variance).
    """

    gain: float = 1.0
    read_noise_e: float = 0.0
    black_level: float = 0.0
    quantisation: bool = True
    shot: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"NoiseModel.gain must be a finite number > 0, got {self.gain!r}")
        if not (math.isfinite(self.read_noise_e) and self.read_noise_e >= 0):
            raise ValueError(
                f"NoiseModel.read_noise_e must be a finite number >= 0, got {self.read_noise_e!r}"
            )

    @classmethod
    def from_settings(cls, settings: sensor_model.SensorSettings) -> NoiseModel:
        """The noise of :func:`bench.model.sensor.apply_electrons` (speckle is not noise here: see module)."""
        return cls(
            gain=sensor_model.gain_counts_per_e(settings),
            read_noise_e=float(settings.read_noise_e),
            black_level=float(settings.black_level_counts),
        )

    def variance(self, mean_counts: np.ndarray) -> np.ndarray:
        """Variance of the counts, count², for mean counts (any shape), float64."""
        mu = np.asarray(mean_counts, dtype=np.float64)
        electrons = np.maximum((mu - self.black_level) / self.gain, 0.0) if self.shot else 0.0
        v = self.gain**2 * (electrons + self.read_noise_e**2)
        if self.quantisation:
            v = v + 1.0 / 12.0
        return np.broadcast_to(v, mu.shape).astype(np.float64)


def _check_params(params) -> np.ndarray:
    p = np.asarray(params, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 4:
        raise ValueError(f"params must have shape (..., 4) ordered (a, r0, c, b), got {p.shape}")
    if not np.all(p[..., 2] > 0):
        raise ValueError("params: the width c (index 2) must be > 0 px")
    return p


def _edges(rows, p):
    """Standardised pixel edges (lo, hi) of shape (..., N) for params (..., 4)."""
    r = np.asarray(rows, dtype=np.float64)
    r0, c = p[..., 1:2], p[..., 2:3]
    return (r - 0.5 - r0) / c, (r + 0.5 - r0) / c


def line_mean(rows, params) -> np.ndarray:
    """Mean counts of the pixel-integrated Gaussian line.

    Parameters
    ----------
    rows : (N,) float
        Pixel-centre rows, px.
    params : (..., 4) float
        ``(a, r0, c, b)``: amplitude (counts), centre (px), sigma (px), background (counts).

    Returns
    -------
    (..., N) float64 counts.
    """
    p = _check_params(params)
    lo, hi = _edges(rows, p)
    g = _SQRT_2PI * p[..., 2:3] * (ndtr(hi) - ndtr(lo))
    return p[..., 3:4] + p[..., 0:1] * g


def line_jacobian(rows, params) -> np.ndarray:
    """Derivatives of :func:`line_mean` in ``(a, r0, c, b)``, (..., N, 4) float64."""
    p = _check_params(params)
    g, d_r0, d_c = _line_terms(p, *_edge_values(*_edges(rows, p)))
    return np.stack([g, d_r0, d_c, np.ones_like(g)], axis=-1)


def _edge_values(lo, hi):
    """``(lo, hi, Phi(lo), Phi(hi), phi~(lo), phi~(hi))`` with ``phi~(u) = exp(-u^2 / 2)``."""
    return lo, hi, ndtr(lo), ndtr(hi), np.exp(-0.5 * lo * lo), np.exp(-0.5 * hi * hi)


def _line_terms(p, lo, hi, n_lo, n_hi, e_lo, e_hi):
    """The pixel integral ``g`` (..., N) and the derivatives of the mean in ``r0`` and ``c``, from
    the standardised pixel edges ``lo``, ``hi``, their normal CDFs ``n_*`` and Gaussians ``e_*``."""
    a, c = p[..., 0:1], p[..., 2:3]
    g = _SQRT_2PI * c * (n_hi - n_lo)
    d_r0 = a * (e_lo - e_hi)  # d/dr0 of the integral of f(r - r0) over the pixel
    d_c = a * (g / c - (hi * e_hi - lo * e_lo))  # d/dc with the edges u = (r -+ 1/2 - r0) / c
    return g, d_r0, d_c


def _fisher(p, noise: NoiseModel, edge_values) -> np.ndarray:
    """Fisher matrix (..., 4, 4) of ``(a, r0, c, b)`` from the pixel edges' values (:func:`_edge_values`).

    Each entry is its own weighted sum over the rows, ``sum_n J_ni w_n J_nj`` (the background's
    derivative is 1), without forming ``J``: term for term and in the same order as
    ``einsum("...ni,...n,...nj->...ij", J, w, J)``, so the same bits, in a third of its time.
    """
    g, d_r0, d_c = _line_terms(p, *edge_values)
    v = noise.variance(p[..., 3:4] + p[..., 0:1] * g)  # the mean of line_mean, from the same g
    w = np.divide(1.0, v, out=np.zeros_like(v), where=v > 0)
    jac = (g, d_r0, d_c, np.ones_like(g))
    out = np.empty(g.shape[:-1] + (4, 4))
    for i, x in enumerate(jac):
        for j, y in enumerate(jac):
            out[..., i, j] = np.einsum("...n,...n,...n->...", x, w, y)
    return out


def fisher_matrix(rows, params, noise: NoiseModel) -> np.ndarray:
    """Fisher information of ``(a, r0, c, b)`` from one column, (..., 4, 4) float64.

    Pixels of zero variance (a noiseless model's empty tails) contribute nothing.
    """
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    p = _check_params(params)
    return _fisher(p, noise, _edge_values(*_edges(rows, p)))


def _window_fisher(p, noise: NoiseModel, reach: int) -> np.ndarray:
    """:func:`fisher_matrix` over the rows ``rint(r0) - reach .. rint(r0) + reach`` of each column.

    Neighbouring pixels share an edge, so the normal CDF and the Gaussian are evaluated once per
    edge (``2 reach + 2`` of them, not ``2 (2 reach + 1)``); the shared edges are the very numbers
    the per-pixel formula computes (half-integers are exact), so the result is the same.
    """
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    r0, c = p[..., 1:2], p[..., 2:3]
    rows = np.rint(r0) + np.arange(-reach, reach + 2, dtype=np.float64)  # one past the last row
    u = (rows - 0.5 - r0) / c  # the lower edge of each row; row k's upper edge is row k+1's lower
    cdf, gauss = ndtr(u), np.exp(-0.5 * u * u)
    lo, hi = u[..., :-1], u[..., 1:]
    return _fisher(p, noise, (lo, hi, cdf[..., :-1], cdf[..., 1:], gauss[..., :-1], gauss[..., 1:]))


def window_reach(width_px, half_window: float = 8.0) -> np.ndarray:
    """Rows either side of the centre that :func:`row_crlb` sees for lines of sigma ``width_px``:
    ``ceil(half_window * c) + 1`` (int array of the input's shape)."""
    return np.ceil(half_window * np.asarray(width_px, dtype=np.float64)).astype(np.int64) + 1


def row_crlb(params, noise: NoiseModel, rows=None, *, half_window: float = 8.0) -> dict[str, np.ndarray]:
    """Cramér–Rao lower bounds on the variance of the line centre, px².

    Parameters
    ----------
    params : (..., 4) float
        ``(a, r0, c, b)`` per column (counts, px, px, counts).
    noise : NoiseModel
    rows : (N,) float or None
        Rows the estimator sees; None: integers within ``half_window * c`` of the centre (a line's
        information lies there; far rows only inform the background), with ``c`` the largest
        width of ``params`` (one window for all; :func:`window_reach`).
    half_window : float
        Window half-width in units of ``c`` when ``rows`` is None.

    Returns
    -------
    dict
        ``estimated``: ``[F^-1]_{r0 r0}`` (nuisance parameters estimated), ``known``:
        ``1 / F_{r0 r0}`` (nuisance known); each (...) float64 px², inf where uninformative.
    """
    p = _check_params(params)
    if rows is None:
        fisher = _window_fisher(p, noise, int(window_reach(np.max(p[..., 2]), half_window)))
    else:
        fisher = fisher_matrix(rows, p, noise)
    f_rr = fisher[..., 1, 1]
    known = np.divide(1.0, f_rr, out=np.full(f_rr.shape, np.inf), where=f_rr > 0)
    # Invert the diagonally scaled matrix: the background's information far from the line can
    # exceed the centre's by many decades; a singular one (no line) gives inf, not an exception.
    d = np.sqrt(np.clip(np.diagonal(fisher, axis1=-2, axis2=-1), 0.0, None))
    ok = np.array(np.all(d > 0, axis=-1))
    d_safe = np.where(d > 0, d, 1.0)
    scaled = fisher / (d_safe[..., :, None] * d_safe[..., None, :])
    ok &= _well_conditioned(np.where(ok[..., None, None], scaled, np.eye(4)))
    inv = np.linalg.inv(np.where(ok[..., None, None], scaled, np.eye(4)))
    estimated = np.where(ok, inv[..., 1, 1] / d_safe[..., 1] ** 2, np.inf)
    return {"estimated": estimated, "known": known}


#: Largest condition number (2-norm) of the scaled Fisher matrix that :func:`row_crlb` inverts.
MAX_CONDITION = 1e12


def _well_conditioned(scaled: np.ndarray) -> np.ndarray:
    """``np.linalg.cond(scaled) < MAX_CONDITION`` for (..., 4, 4) positive semi-definite matrices of
    unit diagonal, (...) bool, with the SVD only where a determinant cannot decide.

    Such a matrix has ``lambda_max <= trace = 4`` and ``lambda_min >= det / lambda_max^3``, so
    ``cond <= 256 / det``: a determinant above ``2560 / MAX_CONDITION`` proves the condition
    number a decade below the limit (a margin far beyond rounding), at a tenth of the SVD's cost.
    """
    flat = scaled.reshape(-1, 4, 4)
    ok = np.linalg.det(flat) > 2560.0 / MAX_CONDITION
    unsure = np.flatnonzero(~ok)
    if unsure.size:
        ok[unsure] = np.linalg.cond(flat[unsure]) < MAX_CONDITION
    return ok.reshape(scaled.shape[:-2])


def gaussian_noise_limit(a: float, c: float, sigma_n: float) -> float:
    """Dense-sampling bound for Gaussian noise of std ``sigma_n`` (counts), px².

    ``2 c sigma_n^2 / (sqrt(pi) a^2)`` for amplitude ``a`` (counts) and sigma ``c`` (px).
    """
    return 2.0 * c * sigma_n**2 / (math.sqrt(math.pi) * a**2)


def poisson_limit(n_electrons: float, c: float) -> float:
    """Bound for a Poisson line of ``n_electrons`` in total, no background: ``c^2 / N``, px²."""
    return c * c / n_electrons


def fit_line(
    rows, profiles, noise: NoiseModel | None = None, *, init=None, iterations: int = 30
) -> np.ndarray:
    """Weighted least-squares fit of the line model to columns (vectorised Gauss–Newton).

    With ``noise`` the weights are ``1 / v(mu)`` at the current fit, re-evaluated each step
    (iteratively reweighted least squares: the Gaussian-approximation maximum-likelihood fit);
    without, plain least squares.

    Parameters
    ----------
    rows : (N,) float
        Rows of the samples, px.
    profiles : (M, N) float
        Counts per column (one column per row of the array).
    noise : NoiseModel or None
    init : (M, 4) float or None
        Starting ``(a, r0, c, b)``; None: from the moments of each profile.
    iterations : int
        Gauss–Newton steps (Levenberg damping keeps each one from increasing the cost).

    Returns
    -------
    (M, 4) float64 ``(a, r0, c, b)``; NaN rows where the fit failed.
    """
    r = np.asarray(rows, dtype=np.float64)
    y = np.atleast_2d(np.asarray(profiles, dtype=np.float64))
    if r.ndim != 1 or y.shape[-1] != r.size:
        raise ValueError(f"profiles must be (M, {r.size}) for {r.size} rows, got {y.shape}")
    if init is None:
        b = np.min(y, axis=1)
        w = np.maximum(y - b[:, None], 0.0)
        s0 = w.sum(axis=1)
        r0 = (w @ r) / np.where(s0 > 0, s0, 1.0)
        var = (w @ (r * r)) / np.where(s0 > 0, s0, 1.0) - r0 * r0
        c = np.sqrt(np.clip(var - 1.0 / 12.0, 0.25, None))
        a = np.max(y, axis=1) - b
        p = np.stack([a, r0, c, b], axis=1)
    else:
        p = np.array(init, dtype=np.float64).reshape(y.shape[0], 4)
    lam = np.full(y.shape[0], 1e-3)

    def cost_and_weights(par):
        mu = line_mean(r, par)
        if noise is None:
            wt = np.ones_like(mu)
        else:
            v = noise.variance(mu)
            wt = np.divide(1.0, v, out=np.zeros_like(v), where=v > 0)
        res = y - mu
        return np.sum(wt * res * res, axis=1), wt, res

    cost, wt, res = cost_and_weights(p)
    eye = np.eye(4)
    for _ in range(iterations):
        jac = line_jacobian(r, p)
        jtw = jac * wt[..., None]
        normal = np.einsum("mni,mnj->mij", jtw, jac)
        grad = np.einsum("mni,mn->mi", jtw, res)
        damped = normal + lam[:, None, None] * np.diagonal(normal, axis1=1, axis2=2)[:, :, None] * eye
        try:
            step = np.linalg.solve(damped, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        trial = p + step
        trial[:, 2] = np.abs(trial[:, 2]) + 1e-9
        new_cost, new_wt, new_res = cost_and_weights(trial)
        better = new_cost <= cost
        p = np.where(better[:, None], trial, p)
        cost = np.where(better, new_cost, cost)
        wt = np.where(better[:, None], new_wt, wt)
        res = np.where(better[:, None], new_res, res)
        lam = np.where(better, lam * 0.3, lam * 10.0)
    bad = ~np.all(np.isfinite(p), axis=1)
    p[bad] = np.nan
    return p


def speckle_row_limit_px(
    contrast: float, wavelength_nm: float, f_number: float, magnification: float, pixel_pitch_um: float
) -> float:
    """Speckle-limited uncertainty of the line centre on the sensor, px.

    ``C lambda / (2 pi sin u')`` with the image-side aperture ``sin u' = 1 / (2 N (1 + M))``,
    over the pixel pitch. Equal to the object-side ``delta_z`` of :func:`speckle_depth_limit_mm`
    times the height sensitivity, because ``sin u = M sin u'`` (sine condition) and a height step
    ``dz`` moves the line's image by ``M sin(theta) dz``.
    """
    for name, value in (
        ("wavelength_nm", wavelength_nm),
        ("f_number", f_number),
        ("pixel_pitch_um", pixel_pitch_um),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"speckle_row_limit_px: {name} must be > 0, got {value!r}")
    sin_u_image = 1.0 / (2.0 * f_number * (1.0 + magnification))
    return contrast * wavelength_nm * 1e-3 / (2.0 * math.pi * sin_u_image) / pixel_pitch_um


def speckle_depth_limit_mm(contrast: float, wavelength_nm: float, sin_u: float, sin_theta: float) -> float:
    """Speckle-limited depth uncertainty ``C lambda / (2 pi sin u sin theta)``, mm.

    ``sin_u``: observation aperture half-angle (object side); ``sin_theta``: triangulation angle.
    """
    if not (sin_u > 0 and sin_theta > 0):
        raise ValueError(
            f"speckle_depth_limit_mm: sin_u and sin_theta must be > 0, got {sin_u!r}, {sin_theta!r}"
        )
    return contrast * wavelength_nm * 1e-6 / (2.0 * math.pi * sin_u * sin_theta)

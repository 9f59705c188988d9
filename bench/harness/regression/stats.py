"""The statistics of the regression check: Welch's t-test per pixel with a Šidák-corrected
level and a pass fraction per channel, and the per-column spread of extracted rows.

Monte Carlo renders are never compared pixel for pixel: a pixel fails when its two-sided p-value
is below ``1 - (1 - alpha)^(1/N)`` (N pixels in the channel), a channel passes when at least
``pass_fraction`` of its pixels pass.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from bench.harness.regression.cases import CHANNELS


def sidak_alpha(alpha: float, n: int) -> float:
    """Per-test level ``1 - (1 - alpha)^(1/n)`` so that n independent tests keep family level alpha."""
    if not 0 < alpha < 1:
        raise ValueError(f"sidak_alpha: alpha must be in (0, 1), got {alpha!r}")
    if n < 1:
        raise ValueError(f"sidak_alpha: n must be >= 1, got {n!r}")
    return float(-np.expm1(np.log1p(-alpha) / n))


def welch_t(
    mean_a: np.ndarray,
    var_mean_a: np.ndarray,
    dof_a: float | np.ndarray,
    mean_b: np.ndarray,
    var_mean_b: np.ndarray,
    dof_b: float | np.ndarray,
    var_floor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Welch's t-test of two Monte Carlo means per pixel.

    Parameters
    ----------
    mean_a, mean_b : (...) float
        The two means.
    var_mean_a, var_mean_b : (...) float
        Estimated variances *of the means* (sample variance / count).
    dof_a, dof_b : float
        Degrees of freedom of those variance estimates (count - 1).
    var_floor : float
        Added to the denominator (known, infinite dof): keeps exactly deterministic pixels finite.

    Returns
    -------
    t : (...) float64
        ``(mean_a - mean_b) / sqrt(var_mean_a + var_mean_b + var_floor)``; 0 where both are 0.
    dof : (...) float64
        Welch-Satterthwaite degrees of freedom.
    p : (...) float64
        Two-sided p-value.
    """
    from scipy import stats

    a = np.asarray(var_mean_a, dtype=np.float64)
    b = np.asarray(var_mean_b, dtype=np.float64)
    total = a + b + float(var_floor)
    diff = np.asarray(mean_a, dtype=np.float64) - np.asarray(mean_b, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(total > 0, diff / np.sqrt(total), np.where(diff == 0, 0.0, np.inf))
        denom = a * a / np.asarray(dof_a, dtype=np.float64) + b * b / np.asarray(dof_b, dtype=np.float64)
        dof = np.where(denom > 0, total * total / denom, np.inf)
    dof = np.maximum(dof, 1.0)
    p = 2.0 * stats.t.sf(np.abs(t), dof)
    return t, dof, p


@dataclasses.dataclass
class ChannelVerdict:
    """Outcome of the per-pixel test on one channel.

    Attributes
    ----------
    channel : str
    n_pixels, n_failed : int
    alpha_pixel : float
        Šidák-corrected per-pixel level.
    pass_fraction, required_fraction : float
    t_map, p_map : (h, w) float64
    passed : bool
    """

    channel: str
    n_pixels: int
    n_failed: int
    alpha_pixel: float
    pass_fraction: float
    required_fraction: float
    t_map: np.ndarray
    p_map: np.ndarray
    passed: bool

    def summary(self) -> str:
        return (
            f"{self.channel}: {self.n_failed}/{self.n_pixels} pixels below p={self.alpha_pixel:.2e} "
            f"(pass fraction {self.pass_fraction:.4f}, need {self.required_fraction}), "
            f"max |t| {np.max(np.abs(self.t_map)):.1f}"
        )


def compare_means(
    test_mean: np.ndarray,
    test_var_mean: np.ndarray,
    test_dof: float | np.ndarray,
    ref_mean: np.ndarray,
    ref_var_mean: np.ndarray,
    ref_dof: float | np.ndarray,
    *,
    channels: tuple[str, ...] = CHANNELS,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    floor_fraction: float = 1e-3,
) -> list[ChannelVerdict]:
    """Per-pixel Welch test with a Šidák-corrected level and a pass fraction, per channel.

    Parameters
    ----------
    test_mean, test_var_mean, ref_mean, ref_var_mean : (C, h, w) float
        Means and variances of the means (radiance², counts², ...).
    test_dof, ref_dof : float or (C, h, w)
        Degrees of freedom of the variance estimates.
    channels : names of the C channels.
    alpha : family-wise level per channel.
    pass_fraction : share of pixels that must pass.
    floor_fraction : the variance floor is ``(floor_fraction * scale)²`` with ``scale`` the mean of
        ``|ref_mean|`` over the channel's window (its signal scale).

    Returns
    -------
    list of ChannelVerdict, one per channel.
    """
    out = []
    for c, name in enumerate(channels):
        scale = float(np.mean(np.abs(ref_mean[c]), dtype=np.float64))
        floor = (floor_fraction * scale) ** 2 if scale > 0 else np.finfo(np.float64).tiny
        dof_t = test_dof if np.ndim(test_dof) == 0 else test_dof[c]
        dof_r = ref_dof if np.ndim(ref_dof) == 0 else ref_dof[c]
        t, _, p = welch_t(test_mean[c], test_var_mean[c], dof_t, ref_mean[c], ref_var_mean[c], dof_r, floor)
        n = int(t.size)
        level = sidak_alpha(alpha, n)
        failed = int(np.count_nonzero(p < level))
        frac = 1.0 - failed / n
        out.append(ChannelVerdict(name, n, failed, level, frac, pass_fraction, t, p, frac >= pass_fraction))
    return out


def image_verdicts(passes, golden, alpha, pass_fraction, channels=CHANNELS) -> list[ChannelVerdict]:
    """Per-channel verdicts of ``passes`` (K, C, h, w) against a golden's mean and pass variance."""
    k = passes.shape[0]
    test_mean = passes.mean(axis=0)
    # Under the null hypothesis the test passes and the golden's variance passes share one
    # per-pass variance: pool them (the golden's many passes dominate the estimate).
    if k > 1:
        pooled = ((k - 1) * passes.var(axis=0, ddof=1) + golden.pass_dof * golden.pass_var) / (
            k - 1 + golden.pass_dof
        )
        dof = k - 1 + golden.pass_dof
    else:
        pooled, dof = golden.pass_var.astype(np.float64), golden.pass_dof
    return compare_means(
        test_mean,
        pooled / k,
        dof,
        golden.mean,
        golden.mean_var,
        golden.mean_dof,
        channels=channels,
        alpha=alpha,
        pass_fraction=pass_fraction,
    )


def rows_mean_std(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and std (ddof 1) of (K, w) rows over the passes that found a line."""
    # Columns where no pass found a line give NaN: numpy's all-NaN-slice warnings are expected.
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(rows, axis=0), np.nanstd(rows, axis=0, ddof=1)

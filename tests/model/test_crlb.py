"""The Cramér–Rao bound of the line centre: derivatives, closed-form limits, and a Monte Carlo
maximum-likelihood fit whose variance must reach the bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.model import crlb, sensor


def test_jacobian_matches_finite_differences():
    rows = np.arange(30.0)
    params = np.array([[80.0, 12.3, 2.1, 5.0], [200.0, 17.8, 0.7, 0.0]])
    jac = crlb.line_jacobian(rows, params)
    for k in range(4):
        step = np.zeros(4)
        step[k] = 1e-6
        numeric = (crlb.line_mean(rows, params + step) - crlb.line_mean(rows, params - step)) / 2e-6
        np.testing.assert_allclose(jac[..., k], numeric, atol=1e-6, rtol=1e-6)


def test_line_mean_integrates_to_the_line_area():
    rows = np.arange(-40.0, 41.0)
    a, c = 50.0, 3.0
    total = crlb.line_mean(rows, np.array([a, 0.3, c, 0.0])).sum()
    assert total == pytest.approx(a * c * math.sqrt(2 * math.pi), rel=1e-9)


def test_gaussian_noise_limit():
    # Fixed-variance noise: var(r0) >= 2 c sigma^2 / (sqrt(pi) a^2) for dense sampling (c >> 1 px).
    noise = crlb.NoiseModel(gain=1.0, read_noise_e=3.0, quantisation=False, shot=False)
    rows = np.arange(0.0, 101.0)
    bound = crlb.row_crlb(np.array([100.0, 50.3, 6.0, 10.0]), noise, rows)
    expected = crlb.gaussian_noise_limit(100.0, 6.0, 3.0)
    assert bound["known"] == pytest.approx(expected, rel=0.005)
    # A symmetric line: the centre is orthogonal to amplitude, width and background.
    assert bound["estimated"] == pytest.approx(bound["known"], rel=1e-3)


def test_poisson_limit():
    # N photo-electrons, no background, no read noise: var(r0) >= c^2 / N (pixelation adds ~1/(12 c^2)).
    noise = crlb.NoiseModel(gain=1.0, read_noise_e=0.0, quantisation=False)
    n, c = 1e4, 5.0
    a = n / (c * math.sqrt(2 * math.pi))
    bound = crlb.row_crlb(np.array([a, 50.2, c, 0.0]), noise, np.arange(0.0, 101.0))
    assert bound["known"] == pytest.approx(crlb.poisson_limit(n, c), rel=0.01)
    assert bound["estimated"] == pytest.approx(crlb.poisson_limit(n, c), rel=0.01)


def test_more_noise_and_estimated_nuisance_never_tighten_the_bound():
    rng = np.random.default_rng(3)
    params = np.column_stack(
        [rng.uniform(20, 200, 50), rng.uniform(20, 30, 50), rng.uniform(0.6, 4, 50), rng.uniform(0, 40, 50)]
    )
    quiet = crlb.row_crlb(params, crlb.NoiseModel(gain=0.03, read_noise_e=5.0))
    loud = crlb.row_crlb(params, crlb.NoiseModel(gain=0.03, read_noise_e=50.0))
    assert np.all(quiet["estimated"] >= quiet["known"] * (1 - 1e-9))
    assert np.all(loud["known"] > quiet["known"])


def test_no_line_is_uninformative_not_an_error():
    bound = crlb.row_crlb(np.array([0.0, 10.0, 2.0, 5.0]), crlb.NoiseModel(gain=0.03, read_noise_e=5.0))
    assert bound["known"] == math.inf and bound["estimated"] == math.inf


def _dense_bound(params, noise, rows):
    """The bound straight from its definition: ``F = J^T diag(1/v) J`` over ``rows`` (..., N),
    then ``1 / F_rr`` and ``[F^-1]_rr`` of the diagonally scaled matrix (inf where cond >= 1e12)."""
    jac = crlb.line_jacobian(rows, params)
    v = noise.variance(crlb.line_mean(rows, params))
    fisher = np.einsum("...ni,...n,...nj->...ij", jac, np.where(v > 0, 1.0 / v, 0.0), jac)
    d = np.sqrt(np.diagonal(fisher, axis1=-2, axis2=-1))
    scaled = fisher / (d[..., :, None] * d[..., None, :])
    ok = np.linalg.cond(scaled) < 1e12
    inv = np.linalg.inv(np.where(ok[..., None, None], scaled, np.eye(4)))
    return {
        "known": 1.0 / fisher[..., 1, 1],
        "estimated": np.where(ok, inv[..., 1, 1] / d[..., 1] ** 2, np.inf),
    }


@pytest.mark.parametrize("speckle", [False, True])
def test_the_window_path_equals_the_dense_formula_for_mixed_widths(speckle):
    # rows=None: one window of the widest line's reach for all, its shared pixel edges evaluated
    # once; the Fisher matrix as ten explicit sums. Random lines: phases, widths 0.3..7 px mixed.
    from bench.model import uncertainty

    rng = np.random.default_rng(11)
    n = 400
    params = np.column_stack(
        [rng.uniform(1, 300, n), rng.uniform(-20, 20, n), rng.uniform(0.3, 7.0, n), rng.uniform(0, 40, n)]
    )
    params[::50, 2] = 0.05  # a line far below a pixel: a and c indistinguishable, no finite bound
    noise = crlb.NoiseModel(gain=0.0255, read_noise_e=5.0)
    if speckle:
        noise = uncertainty.SpeckledNoise(
            gain=0.0255, read_noise_e=5.0, contrast=0.2, background=params[:, 3:4]
        )
    reach = int(math.ceil(8.0 * params[:, 2].max())) + 1
    rows = np.rint(params[:, 1:2]) + np.arange(-reach, reach + 1.0)
    fast, dense = crlb.row_crlb(params, noise), _dense_bound(params, noise, rows)
    assert np.isinf(fast["estimated"][::50]).all()
    for key in ("known", "estimated"):
        assert np.array_equal(np.isinf(fast[key]), np.isinf(dense[key]))
        finite = np.isfinite(dense[key])
        np.testing.assert_allclose(fast[key][finite], dense[key][finite], rtol=1e-9)


def test_the_condition_shortcut_decides_like_the_svd():
    # Scaled Fisher-like matrices (PSD, unit diagonal) from well to badly conditioned: the
    # determinant shortcut must give np.linalg.cond(m) < 1e12 wherever it decides.
    rng = np.random.default_rng(2)
    base = rng.standard_normal((3000, 4, 6))
    base[:, 3] = base[:, 2] + rng.choice([1e-1, 1e-3, 1e-5, 1e-6, 1e-7, 1e-9], 3000)[:, None] * base[:, 3]
    m = base @ base.transpose(0, 2, 1)
    d = np.sqrt(np.diagonal(m, axis1=1, axis2=2))
    m /= d[:, :, None] * d[:, None, :]
    expected = np.linalg.cond(m) < 1e12
    assert expected.any() and not expected.all()
    assert np.array_equal(crlb._well_conditioned(m), expected)


def test_one_line_gets_the_window_of_a_batch_of_one():
    noise = crlb.NoiseModel(gain=0.03, read_noise_e=5.0)
    line = np.array([120.0, 10.3, 1.7, 6.0])
    one, batch = crlb.row_crlb(line, noise), crlb.row_crlb(line[None, :], noise)
    assert one["estimated"].shape == () and np.isfinite(one["estimated"])
    assert one["estimated"] == batch["estimated"][0] and one["known"] == batch["known"][0]


def test_fit_recovers_noise_free_parameters():
    rows = np.arange(21.0)
    truth = np.array([[150.0, 10.37, 1.8, 30.0], [40.0, 9.6, 3.1, 2.0]])
    fit = crlb.fit_line(rows, crlb.line_mean(rows, truth))
    np.testing.assert_allclose(fit, truth, rtol=1e-6, atol=1e-6)


def test_maximum_likelihood_fit_reaches_the_bound():
    """Monte Carlo: columns exposed by the bench's own sensor (Poisson, read noise, 8-bit ADC), fitted by
    iteratively reweighted least squares (the Gaussian-approximation ML fit); var(r0) ~ CRLB."""
    settings = sensor.SensorSettings(
        gain_counts_per_e=255.0 / 10_000.0,
        read_noise_e=10.0,
        full_well_e=12_000.0,
        bits=8,
        speckle_contrast=0.0,
    )
    noise = crlb.NoiseModel.from_settings(settings)
    rng = np.random.default_rng(7)
    m, rows = 3000, np.arange(24.0)
    truth = np.column_stack(
        [np.full(m, 150.0), 11.5 + rng.uniform(-0.5, 0.5, m), np.full(m, 2.0), np.full(m, 30.0)]
    )
    mean_counts = crlb.line_mean(rows, truth)  # (m, 24)
    laser_e = ((mean_counts - 30.0) / noise.gain).T  # (24, m): rows x columns for the sensor
    counts = sensor.apply_electrons(laser_e, 30.0 / noise.gain, settings, seed=11).T.astype(np.float64)
    fit = crlb.fit_line(rows, counts, noise)
    err = fit[:, 1] - truth[:, 1]
    assert np.isfinite(err).all()
    bound = crlb.row_crlb(truth, noise, rows)["estimated"]
    ratio = np.var(err) / np.mean(bound)
    assert 0.85 <= ratio <= 1.2, ratio
    assert abs(np.mean(err)) < 3 * math.sqrt(np.mean(bound) / m) + 1e-3  # ML is unbiased here
    # An inefficient estimator (plain centroid of the whole column, background included) is far off.
    centroid = (counts @ rows) / counts.sum(axis=1)
    assert np.var(centroid - truth[:, 1]) > 3 * np.mean(bound)


def test_speckle_limits_agree_between_sensor_and_object_space():
    # sin u = M sin u' (sine condition) and a height step dz moves the image by M sin(theta) dz / pitch.
    c, lam, n, mag, pitch, sin_theta = 0.1, 660.0, 4.0, 0.05, 6.0, 0.35
    row_px = crlb.speckle_row_limit_px(c, lam, n, mag, pitch)
    sin_u = mag / (2 * n * (1 + mag))
    depth = crlb.speckle_depth_limit_mm(c, lam, sin_u, sin_theta)
    sensitivity = mag * sin_theta / (pitch * 1e-3)  # px per mm
    assert depth * sensitivity == pytest.approx(row_px, rel=1e-12)
    assert crlb.speckle_row_limit_px(0.0, lam, n, mag, pitch) == 0.0


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: crlb.NoiseModel(gain=0.0), "gain"),
        (lambda: crlb.row_crlb(np.array([1.0, 2.0, 3.0]), crlb.NoiseModel()), "shape"),
        (lambda: crlb.row_crlb(np.array([1.0, 2.0, -1.0, 0.0]), crlb.NoiseModel()), "width"),
        (lambda: crlb.fisher_matrix(np.arange(5.0), np.array([1.0, 2.0, 1.0, 0.0]), "noise"), "NoiseModel"),
        (lambda: crlb.speckle_depth_limit_mm(0.1, 660.0, 0.0, 0.3), "sin_u"),
    ],
)
def test_bad_input_is_one_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()

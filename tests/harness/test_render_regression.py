"""Rendered-image regression against the stored goldens (:mod:`bench.harness.regression`).

Per case: a per-pixel Welch test (Šidák-corrected, pass fraction) of a few low-spp passes against
the golden's reference mean, and the cheaper gate on what is scored, the rows ``cog`` and
``gaussian`` extract from the noise-free expected frame. Mutation checks prove the test can fail:
moving the laser by 0.1 px (the world shift computed through the camera model) or changing its
power by 2 % fails, another seed passes, and the statistic is calibrated under the null.

On failure the render, the reference and the t-map are written to the folder named in the
assertion message. ``LASERBENCH_REGEN_GOLDENS=1`` regenerates the goldens first.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from bench import settings
from bench.harness import regression as reg

pytestmark = pytest.mark.regression
NAMES = list(reg.CASES)


@pytest.fixture(scope="session")
def goldens(variant):
    """The stored goldens (regenerated first when ``LASERBENCH_REGEN_GOLDENS=1``)."""
    if settings.regen_goldens():
        reg.regenerate()
    return {name: reg.Golden.load(reg.golden_path(name)) for name in NAMES}


@pytest.fixture(scope="module")
def results(goldens, tmp_path_factory):
    """Check results per case, computed once (seeds 0 .. test_passes-1, unused by the goldens)."""
    cache = {}

    def get(name):
        if name not in cache:
            result = reg.check(name, golden=goldens[name])
            if not result.passed:
                reg.write_diagnostics(result, tmp_path_factory.mktemp(f"regression-{name}"))
            cache[name] = result
        return cache[name]

    return get


@pytest.mark.parametrize("name", NAMES)
def test_image_matches_golden(results, name):
    result = results(name)
    assert result.images_passed, result.summary()


@pytest.mark.parametrize("name", NAMES)
def test_extracted_rows_match_golden(results, name):
    result = results(name)
    assert result.rows_passed, result.summary()


def test_goldens_are_small_and_carry_provenance():
    for name in NAMES:
        path = reg.golden_path(name)
        assert path.stat().st_size < 1_000_000, path
        prov = json.loads(path.with_suffix(".json").read_text())
        golden = reg.Golden.load(path)
        assert golden.provenance == prov
        for key in ("versions", "created", "window_rows_cols", "scene_file_sha256_16"):
            assert key in prov, (name, key)
        if prov["kind"] == "render":
            assert prov["versions"]["mitsuba"] and prov["versions"]["drjit"]
            assert prov["variant"] and prov["reference_spp"] > prov["test_spp"]
        assert golden.mean.shape == golden.pass_var.shape == golden.mean_var.shape
        assert np.all(golden.pass_var >= 0) and np.all(golden.mean_var >= 0)


def test_statistic_is_calibrated_under_the_null(results):
    """Where there is signal, t ~ t(dof) ≈ N(0, 1) for an unchanged scene: the test is neither
    blind (a huge variance would pass anything) nor trigger-happy."""
    for name in NAMES:
        result = results(name)
        verdict, ref = result.channels[0], result.golden.mean[0]
        signal = ref > 0.1 * ref.max()
        t = verdict.t_map[signal]
        assert t.size > 1000, name
        assert 0.85 < t.std() < 1.15, (name, t.std())
        frac = np.mean(np.abs(t) > 2)
        assert 0.025 < frac < 0.07, (name, frac)


def test_another_seed_passes(goldens):
    case = reg.CASES["profile_target"]
    result = reg.check_render_case(case, goldens["profile_target"], range(900, 900 + case.test_passes))
    assert result.passed, result.summary()


@pytest.fixture(scope="module")
def profile_case(variant):
    case = reg.CASES["profile_target"]
    loaded = reg.load_case(case)
    return case, loaded


def test_laser_shift_of_a_tenth_pixel_fails(goldens, profile_case, tmp_path):
    case, loaded = profile_case
    shift_mm = reg.laser_shift_for_rows(loaded.camera, loaded.lasers[0], 0.1)
    result = reg.check_render_case(
        case, goldens["profile_target"], range(case.test_passes), laser_shift_mm=shift_mm
    )
    assert not result.images_passed, result.summary()
    assert not result.rows_passed, result.summary()
    # The rows moved by the intended 0.1 px (median over the belt and targets).
    d = result.rows[0].rows - result.rows[0].reference
    assert abs(np.nanmedian(d)) == pytest.approx(0.1, abs=0.01)
    folder = reg.write_diagnostics(result, tmp_path / "diag")
    for f in ("laser_render.png", "laser_reference.png", "laser_t.png", "diagnostics.exr", "summary.txt"):
        assert (folder / f).is_file(), f


def test_laser_power_two_percent_fails(goldens, profile_case):
    case, _ = profile_case
    result = reg.check_render_case(case, goldens["profile_target"], range(case.test_passes), power_scale=1.02)
    laser = result.channels[0]
    assert not laser.passed, result.summary()
    # Power changes the laser channel only; the ambient channel still passes.
    assert result.channels[1].passed, result.summary()


def test_laser_shift_moves_the_ray_cast_truth_by_the_same_amount(profile_case):
    """The mutation's world shift is right: ground truth on the belt moves by 0.1 px."""
    from bench.render import truth

    case, loaded = profile_case
    shift_mm = reg.laser_shift_for_rows(loaded.camera, loaded.lasers[0], 0.1)
    moved = reg.load_case(case, laser_shift_mm=shift_mm)
    a = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    b = truth.compute_truth(moved.scene, moved.camera, moved.lasers[0])
    belt_a = (a.state == "valid") & (np.abs(a.height_mm) < 1e-6)
    belt_b = (b.state == "valid") & (np.abs(b.height_mm) < 1e-6)
    cols = np.intersect1d(a.cols[belt_a], b.cols[belt_b])
    ra = {c: r for c, r in zip(a.cols[belt_a], a.rows[belt_a], strict=True)}
    rb = {c: r for c, r in zip(b.cols[belt_b], b.rows[belt_b], strict=True)}
    d = np.array([rb[c] - ra[c] for c in cols])
    assert len(cols) > 200
    assert np.median(d) == pytest.approx(0.1, abs=0.005)


def test_sidak_and_welch_match_their_definitions():
    assert reg.sidak_alpha(0.01, 1) == pytest.approx(0.01)
    n = 35840
    assert (1 - reg.sidak_alpha(0.01, n)) ** n == pytest.approx(0.99, rel=1e-9)
    rng = np.random.default_rng(4)
    a, b = rng.normal(0, 1, 12), rng.normal(0.3, 2, 40)
    t, dof, p = reg.welch_t(a.mean(), a.var(ddof=1) / 12, 11, b.mean(), b.var(ddof=1) / 40, 39)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert float(t) == pytest.approx(ref.statistic, rel=1e-9)
    assert float(p) == pytest.approx(ref.pvalue, rel=1e-9)
    # Exactly deterministic pixels (0 = 0, no variance): t = 0, p = 1, not NaN.
    t, _, p = reg.welch_t(np.zeros(3), np.zeros(3), 5, np.zeros(3), np.zeros(3), 5)
    assert np.all(t == 0) and np.all(p == 1)


def test_golden_round_trip_and_regeneration_entry_point(tmp_path):
    """Save/load keeps every array, and ``laserbench regression regenerate`` writes a golden
    (the analytic case with few seeds, to stay fast)."""
    import dataclasses

    case = dataclasses.replace(reg.CASES["textbook_profile"], variance_passes=6)
    golden = reg.generate_textbook_golden(case)
    path = golden.save(tmp_path / "tb.npz")
    back = reg.Golden.load(path)
    assert np.array_equal(back.mean, golden.mean.astype(np.float32))
    assert np.array_equal(back.extra["expected"], golden.extra["expected"])
    for k in golden.rows:
        assert np.array_equal(back.rows[k], golden.rows[k], equal_nan=True)
    assert back.provenance["variance_passes"] == 6
    with pytest.raises(ValueError, match="unknown regression case"):
        reg.regenerate(["no_such_case"], tmp_path)
    from typer.testing import CliRunner

    from bench.cli.main import app

    result = CliRunner().invoke(app, ["regression", "regenerate", "no_such_case", "--dir", str(tmp_path)])
    assert result.exit_code == 2 and "unknown regression case" in result.output
    with pytest.raises(FileNotFoundError, match="regenerate"):
        reg.Golden.load(tmp_path / "missing.npz")

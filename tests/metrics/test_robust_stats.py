"""Tests of bench.metrics.robust_stats (robust per-segment errors, paired bootstrap, Pareto ranking)
and how scoring, scores.json and the tables carry them."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from bench.metrics import robust_stats
from bench.metrics.score import SCORE_COLUMNS, read_scores, score_line, scores_markdown, write_scores
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable

CAL = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=100.0, px_per_mm=2.0)


def flat_truth(width: int, row: float = 50.0) -> TruthTable:
    return TruthTable.from_columns(
        np.full(width, row),
        np.full(width, (100.0 - row) / 2.0),
        np.full(width, "valid"),
        np.zeros(width, bool),
    )


def test_one_gross_column_leaves_the_inlier_statistics_alone():
    """The issue's case: one column on the belt 35.6 px away turns the rms to ~1.4 px."""
    rng = np.random.default_rng(1)
    err = rng.normal(0.0, 0.05, 640)
    clean = robust_stats.robust_error_stats(err)
    err[100] = 35.6
    hit = robust_stats.robust_error_stats(err)
    assert np.sqrt(np.mean(err**2)) > 1.3
    assert hit["gross_errors"] == 1 and clean["gross_errors"] == 0
    assert hit["inlier_rms_px"] == pytest.approx(np.sqrt(np.mean(np.delete(err, 100) ** 2)))
    assert hit["inlier_rms_px"] < 0.06
    assert abs(hit["median_abs_px"] - clean["median_abs_px"]) < 0.002
    assert hit["inlier_bias_px"] == pytest.approx(np.delete(err, 100).mean())


def test_gross_threshold_and_empty_segments():
    err = np.array([0.2, -0.6, 1.5, -3.0])
    assert robust_stats.robust_error_stats(err, 1.0)["gross_errors"] == 2
    assert robust_stats.robust_error_stats(err, 0.5)["gross_errors"] == 3
    all_gross = robust_stats.robust_error_stats(np.array([2.0, -4.0]))
    assert all_gross["gross_errors"] == 2 and math.isnan(all_gross["inlier_rms_px"])
    assert all(math.isnan(v) for v in robust_stats.robust_error_stats(np.array([])).values())


def test_score_line_writes_the_robust_fields_and_takes_the_threshold():
    truth = flat_truth(20)
    line = np.full(20, 50.1)
    line[3] = 54.0  # one gross error, 4 px
    line[7] = 51.5  # 1.5 px: gross at 1 px, an inlier at 2 px
    normal = next(
        r for r in score_line(truth, line, CAL, scene="s", extractor="e") if r["segment"] == "normal"
    )
    assert normal["gross_errors"] == 2
    assert normal["inlier_rms_px"] == pytest.approx(0.1)
    assert normal["inlier_rms_px"] <= normal["rms_px"]
    assert normal["median_abs_px"] == pytest.approx(0.1)
    loose = score_line(truth, line, CAL, scene="s", extractor="e", gross_px=2.0)[0]
    assert loose["gross_errors"] == 1
    with pytest.raises(ValueError, match="gross_px must be a number > 0"):
        score_line(truth, line, CAL, scene="s", extractor="e", gross_px=0.0)
    md = scores_markdown([normal], gross_px=2.0)
    assert "gross_errors (>2 px)" in md.splitlines()[0]


def test_scores_csv_round_trip_and_older_tables(tmp_path):
    rows = score_line(flat_truth(8), np.full(8, 50.2), CAL, scene="s", extractor="e")
    write_scores(tmp_path / "scores.csv", rows)
    back = read_scores(tmp_path / "scores.csv")
    assert back[0]["gross_errors"] == 0 and back[0]["inlier_rms_px"] == pytest.approx(0.2)
    # A table from before the robust columns: readable, the new fields NaN.
    older = [k for k in SCORE_COLUMNS if k not in robust_stats.ROBUST_COLUMNS]
    with open(tmp_path / "old.csv", "w", newline="") as f:
        w = csv.DictWriter(f, older)
        w.writeheader()
        w.writerows(
            {k: ("" if isinstance(r[k], float) and math.isnan(r[k]) else r[k]) for k in older} for r in rows
        )
    old = read_scores(tmp_path / "old.csv")
    assert old[0]["mean_abs_px"] == pytest.approx(0.2) and math.isnan(old[0]["inlier_rms_px"])


def _scipy_paired_interval(abs_a: np.ndarray, abs_b: np.ndarray) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of mean(abs_a - abs_b) by scipy (columns resampled in pairs)."""
    from scipy import stats

    res = stats.bootstrap(
        (abs_a, abs_b),
        lambda a, b, axis: np.mean(a - b, axis=axis),
        paired=True,
        vectorized=True,  # one numpy call per batch of resamples, not 20 000 Python calls
        n_resamples=20_000,
        method="percentile",
        random_state=np.random.default_rng(11),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def test_the_bootstrap_intervals_agree_with_scipy():
    """compare_extractors' interval is scipy.stats.bootstrap's on the same columns, up to the
    Monte Carlo noise of 2000 resamples (~0.06 of the bound's sigma; allowed: 0.1 of the width)."""
    rng = np.random.default_rng(2)
    n = 500
    shared = rng.normal(0, 0.1, n)  # the scene's difficulty, common to every extractor
    errors = {
        "better": {"normal": shared + 0.01 * np.sign(shared)},
        "worse": {"normal": shared + (0.03 + np.abs(rng.normal(0, 0.02, n))) * np.sign(shared)},
        "twin": {"normal": shared + rng.normal(0, 0.01, n)},
        "echo": {"normal": shared + rng.normal(0, 0.01, n)},
    }
    errors["twin"]["normal"][:25] = np.nan  # twin misses 25 columns: only shared columns count
    comps = {(c["a"], c["b"]): c for c in robust_stats.compare_extractors(errors)}
    for (a, b), c in comps.items():
        ea, eb = errors[a]["normal"], errors[b]["normal"]
        both = np.isfinite(ea) & np.isfinite(eb)
        abs_a, abs_b = np.abs(ea[both]), np.abs(eb[both])
        lo, hi = _scipy_paired_interval(abs_a, abs_b)
        assert c["n"] == both.sum()
        assert c["diff_mean_abs_px"] == pytest.approx(np.mean(abs_a - abs_b), abs=1e-12)
        tol = 0.1 * (hi - lo)
        assert c["ci95"][0] == pytest.approx(lo, abs=tol), (a, b)
        assert c["ci95"][1] == pytest.approx(hi, abs=tol), (a, b)
        assert c["significant"] == (lo > 0 or hi < 0), (a, b)
    assert comps[("better", "worse")]["significant"]  # better by ~0.04 px
    assert not comps[("twin", "echo")]["significant"]  # the same error up to zero-mean noise


def test_compare_extractors_and_the_not_significant_best():
    rng = np.random.default_rng(3)
    base = rng.normal(0, 0.1, 300)
    errors = {
        "a": {"normal": base + rng.normal(0, 0.002, 300)},
        "b": {"normal": base + rng.normal(0, 0.002, 300)},
        "c": {"normal": 3 * base},
    }
    errors["b"]["normal"][:10] = np.nan  # b misses 10 columns: only shared columns are compared
    comps = robust_stats.compare_extractors(errors)
    assert {(c["a"], c["b"]) for c in comps} == {("a", "b"), ("a", "c"), ("b", "c")}
    for c in comps:
        assert {"a", "b", "segment", "diff_mean_abs_px", "ci95"} <= set(c) and c["segment"] == "normal"
        assert c["ci95"][0] <= c["diff_mean_abs_px"] <= c["ci95"][1]
    ab = next(c for c in comps if (c["a"], c["b"]) == ("a", "b"))
    assert ab["n"] == 290 and not ab["significant"]
    assert next(c for c in comps if c["b"] == "c" and c["a"] == "a")["significant"]
    rows = [
        {
            "extractor": n,
            "segment": "normal",
            "status": "ok",
            "mean_abs_px": float(np.nanmean(np.abs(e["normal"]))),
        }
        for n, e in errors.items()
    ]
    ties = robust_stats.best_not_significant(rows, comps)
    assert set(ties) == {"normal"} and {ties["normal"]["best"], ties["normal"]["runner_up"]} == {"a", "b"}
    lo, hi = ties["normal"]["ci95"]
    assert lo <= 0 <= hi
    # Without b, a's lead over c is real: nothing is marked.
    assert robust_stats.best_not_significant([r for r in rows if r["extractor"] != "b"], comps) == {}
    json.dumps(comps)  # plain JSON types


def test_pareto_ranks_by_inlier_rms_with_the_gross_rate():
    rows = [
        {"extractor": "fast", "segment": "normal", "status": "ok", "n": 100, "valid_rate": 1.0,
         "gross_errors": 5.0, "inlier_rms_px": 0.2, "ms_per_frame": 0.1},
        {"extractor": "good", "segment": "normal", "status": "ok", "n": 100, "valid_rate": 0.5,
         "gross_errors": 1.0, "inlier_rms_px": 0.05, "ms_per_frame": 1.0},
        {"extractor": "slow", "segment": "normal", "status": "ok", "n": 100, "valid_rate": 1.0,
         "gross_errors": 0.0, "inlier_rms_px": 0.1, "ms_per_frame": 5.0},
        {"extractor": "bad", "segment": "normal", "status": "crashed", "n": 100, "valid_rate": math.nan,
         "gross_errors": math.nan, "inlier_rms_px": math.nan, "ms_per_frame": math.nan},
    ]  # fmt: skip
    ranking = robust_stats.pareto_ranking(rows)
    assert [p["extractor"] for p in ranking] == ["good", "slow", "fast"]
    assert [p["on_front"] for p in ranking] == [True, False, True]
    assert ranking[0]["gross_rate"] == pytest.approx(0.02)  # 1 of the 50 reported columns

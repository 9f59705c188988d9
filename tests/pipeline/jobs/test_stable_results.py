"""A re-run with the same results leaves the tracked tables as they are (timings aside)."""

import json

from bench.pipeline.frames.frame import analytic_frame
from bench.pipeline.jobs.suite import write_scene_scores
from bench.render import scene


def _rows(ms: float, mean_abs: float) -> list[dict]:
    from bench.metrics.score import SCORE_COLUMNS

    row = {k: float("nan") for k in SCORE_COLUMNS}
    row.update(scene="textbook_profile", extractor="cog", status="ok", segment="normal", n=10)
    row.update(ms_per_frame=ms, mean_abs_px=mean_abs)
    return [row]


def test_scores_differing_only_in_timing_are_not_rewritten_and_a_changed_result_is(tmp_path):
    frame = analytic_frame(scene.resolve("textbook_profile"))
    write_scene_scores(tmp_path, _rows(1.0, 0.05), frame, outcomes={"cog": {"status": "ok", "seconds": 1.0}})
    tables = ("scores.csv", "scores.md")
    first = {name: (tmp_path / name).read_bytes() for name in tables}
    write_scene_scores(tmp_path, _rows(7.0, 0.05), frame, outcomes={"cog": {"status": "ok", "seconds": 9.0}})
    assert {name: (tmp_path / name).read_bytes() for name in tables} == first  # only the timing differed
    # scores.json says what this run did: rewritten every run.
    assert json.loads((tmp_path / "scores.json").read_text())["outcomes"]["cog"]["seconds"] == 9.0
    write_scene_scores(tmp_path, _rows(7.0, 0.06), frame, outcomes={"cog": {"status": "ok", "seconds": 9.0}})
    rows = json.loads((tmp_path / "scores.json").read_text())["rows"]
    assert rows[0]["mean_abs_px"] == 0.06 and rows[0]["ms_per_frame"] == 7.0  # a new result: rewritten

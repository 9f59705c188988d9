"""`run` writes rows.csv for every scene, the same from fresh and from memoised extractor results."""

from __future__ import annotations

import csv
import json

from bench.pipeline.frames.frame import produce_frame
from bench.pipeline.jobs.suite import run_suite
from bench.render import scene


def test_rows_csv_is_the_same_from_the_results_cache(tmp_path):
    source = scene.resolve("textbook_profile")
    frame = produce_frame(source, seed=0)

    def get_frame(_):
        return frame, "test-frame-key-rows"

    outcomes = {}
    for out in ("a", "b"):
        run_suite(
            [source],
            ["cog", "gaussian[half_width=4]"],
            tmp_path / out,
            get_frame=get_frame,
            cache_root=tmp_path / "cache",
            outcomes_by_scene=outcomes,
        )
    assert all(o["memoised"] for o in outcomes["textbook_profile"].values())  # the second run
    first = (tmp_path / "a" / "textbook_profile" / "rows.csv").read_text()
    assert first == (tmp_path / "b" / "textbook_profile" / "rows.csv").read_text()
    with open(tmp_path / "a" / "textbook_profile" / "rows.csv") as f:
        recs = list(csv.DictReader(f))
    assert {r["extractor"] for r in recs} == {"cog", "gaussian[half_width=4]"}
    cog = [r for r in recs if r["extractor"] == "cog"]
    assert len(cog) == 640 and all(r["width"] and r["peak"] for r in cog if r["valid"] == "1")
    shadow = [r for r in cog if 256 <= int(r["col"]) < 293]
    assert all(r["valid"] == "0" and r["row"] == "" and r["height_mm"] == "" for r in shadow)
    scores = json.loads((tmp_path / "a" / "textbook_profile" / "scores.json").read_text())
    assert set(scores["outcomes"]) == {"cog", "gaussian[half_width=4]"}

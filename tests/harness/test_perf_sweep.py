"""The perf harness's sweep section: start-up and steady state from the cells' finish times, the
2-vs-1 verdict, the projection's start-up, and perf.md's lines for them.

The one real sweep here runs in this process on the analytic ``textbook_profile`` (no Mitsuba,
no Dask), so it stays well under 2 s; the ``laserbench sweep`` runs that ``laserbench perf``
times are left to the full harness.
"""

from __future__ import annotations

import json
import time

import pytest

from bench.harness import perf_sweep
from bench.harness.perf_sweep import STEADY_TARGET, project, steady_state, sweep_markdown, sweep_phases
from bench.pipeline.sweep import engine as sweep
from bench.pipeline.sweep.spec import parse_spec_text

PHASES = ("startup_s", "ramp_s", "steady_s", "tail_s")


def two_workers(start: float, cell: float, lag: float, per_worker: int) -> list[float]:
    """Finish times of two workers in step, the second ``lag`` s behind, ``cell`` s a cell."""
    return [start + lag * b + cell * k for b in (0, 1) for k in range(1, per_worker + 1)]


def test_phases_add_up_to_the_run_and_start_the_steady_window_after_every_workers_first_cell():
    finished = two_workers(start=5.0, cell=1.0, lag=0.3, per_worker=4)  # 6.0, 6.3, 7.0, ..., 9.3
    p = sweep_phases(100.0, [100.0 + t for t in finished[::-1]], 100.0 + 9.8, workers=2)
    assert p["cells"] == 8 and p["workers"] == 2
    assert p["startup_s"] == pytest.approx(6.0)  # launch to the first finished cell
    assert p["ramp_s"] == pytest.approx(0.3)  # to the second worker's first cell
    assert p["steady_cells"] == 6 and p["steady_s"] == pytest.approx(3.0)
    # Two workers at 1 s a cell: 2 cells/s. Counting from the first finish would give 7 / 3.3.
    assert p["steady_cells_per_s"] == pytest.approx(2.0)
    assert p["tail_s"] == pytest.approx(0.5)
    assert sum(p[k] for k in PHASES) == pytest.approx(p["whole_s"]) and p["whole_s"] == pytest.approx(9.8)
    assert p["whole_cells_per_s"] == pytest.approx(8 / 9.8)

    one = sweep_phases(0.0, [4.0 + 2.0 * k for k in range(1, 6)], 15.0, workers=1)
    assert (one["startup_s"], one["ramp_s"], one["steady_cells"]) == (6.0, 0.0, 4)
    assert one["steady_cells_per_s"] == pytest.approx(0.5)


def test_phases_without_a_steady_window_say_so():
    assert sweep_phases(0.0, [3.0, 3.5], 4.0, workers=2)["steady_cells_per_s"] is None  # n = w
    empty = sweep_phases(0.0, [], 4.0, workers=2)
    assert empty["cells"] == 0 and empty["startup_s"] is None and empty["steady_cells_per_s"] is None


def test_steady_verdict_follows_the_measured_ratio():
    def speedup(rate_1, rate_2):
        phases = {
            w: sweep_phases(0.0, [5.0 + k / r for k in range(1, 11)], 20.0, workers=1)
            for w, r in (("1", rate_1), ("2", rate_2))
        }
        a, b = phases["1"]["steady_cells_per_s"], phases["2"]["steady_cells_per_s"]
        return {"phases": phases, "steady_ratio": b / a}

    meets, misses = steady_state(speedup(1.0, 1.9)), steady_state(speedup(1.0, 1.7))
    assert meets["ratio"] == pytest.approx(1.9) and meets["meets"] is True
    assert misses["ratio"] == pytest.approx(1.7) and misses["meets"] is False
    assert meets["target_ratio"] == STEADY_TARGET == 1.8
    assert meets["workers_2_cells_per_s"] == pytest.approx(1.9) and meets["workers_1_startup_s"] == 6.0
    assert steady_state({"phases": {}, "steady_ratio": None})["meets"] is None


def test_projection_adds_the_start_up_once_and_keeps_the_limits():
    plain = project(0.5, scheduler_s=0.01, client_s=0.005, entry_bytes=7e5)["machines"]
    late = project(0.5, scheduler_s=0.01, client_s=0.005, entry_bytes=7e5, startup_s=40.0)
    for m, r in late["machines"].items():
        assert r["compute_s"] == plain[m]["compute_s"] and r["bottleneck"] == plain[m]["bottleneck"]
        assert r["wall_s"] == pytest.approx(plain[m]["wall_s"] + 40.0)
    assert late["startup_s"] == 40.0


def test_in_process_sweep_records_when_each_cell_reached_the_client(tmp_path, monkeypatch):
    """Finish times of a real (in-process, analytic) sweep bracket each cell's own compute."""
    monkeypatch.setenv("LASERBENCH_CACHE", str(tmp_path / "cache"))
    text = 'scenes = ["textbook_profile"]\nextractors = ["cog"]\nseeds = [0, 1]\n'
    spec = parse_spec_text(text, tmp_path / "spec.toml")
    launched = time.time()
    summary, rows = sweep.run_sweep(spec, tmp_path / "out", workers=0)
    ended = time.time()
    assert summary["cells"]["done"] == 2
    records = [json.loads(p.read_text()) for p in (tmp_path / "out" / sweep.CELLS_DIR).glob("*.json")]
    records.sort(key=lambda r: r["finished_unix_s"])
    finished = [r["finished_unix_s"] for r in records]
    assert launched <= finished[0] < finished[1] <= ended
    p = sweep_phases(launched, finished, ended, workers=1)
    # One cell at a time: start-up holds the first cell's compute, the steady window the others'.
    assert p["startup_s"] >= records[0]["timings_s"]["cell"]
    assert p["steady_s"] >= sum(r["timings_s"]["cell"] for r in records[1:])
    assert p["steady_cells"] == 1 and p["steady_cells_per_s"] == pytest.approx(1 / p["steady_s"])
    assert all(p[k] >= 0 for k in PHASES)
    # The finish time stays out of the tables (and the cell keys).
    header = (tmp_path / "out" / "sweep.csv").read_text().splitlines()[0].split(",")
    assert "finished_unix_s" not in header and all("finished_unix_s" not in r for r in rows)


def test_sweep_markdown_prints_the_phases_the_verdict_and_the_command():
    runs = {
        1: {"wall_s": 30.0, "phases": sweep_phases(0.0, [10.0 + 2.5 * k for k in range(8)], 30.0, 1)},
        2: {"wall_s": 23.0, "phases": sweep_phases(0.0, two_workers(12.0, 2.5, 0.2, 4), 23.0, 2)},
    }
    speedup = perf_sweep._speedup(runs)
    # Steady: 1 worker 7 cells over 17.5 s = 0.4/s; 2 workers 6 cells over 7.5 s = 0.8/s.
    assert speedup["steady_ratio"] == pytest.approx(2.0) and speedup["ratio"] == pytest.approx(30 / 23)
    section = {
        "scene": "profile_target",
        "cells": 8,
        "spp": 16,
        "command": "laserbench perf --quick",
        "speedup": speedup,
        "steady_state": steady_state(speedup),
        "overhead": dict.fromkeys(
            ("direct_s", "dask_1_worker_s", "overhead_share", "cell_s", "dispatch_per_cell_s"), 0.1
        )
        | {"dispatch_share": 0.01, "noop_task_s": 0.002},
        "projection": project(0.8, 0.002, 0.001, 7e5, startup_s=14.7),
    }
    text = "\n".join(sweep_markdown(section))
    assert "`laserbench perf --quick`" in text
    assert "2.00 x (0.800 against 0.400 cells/s; target ≥ 1.8 x: **meets**)" in text
    assert "| one render thread per worker thread (default) | 2 | 14.5 | 0.2 | 7.5 | 6 | 0.800 |" in text
    assert "Start-up 10.0 s with 1 worker, 14.5 s with 2" in text
    assert "(14.7 s, once)" in text

"""Sweeps: the TOML spec, the cell expansion, the engine (in-process and on a Dask LocalCluster),
resuming, a failing cell, a killed worker, and the command's one-line refusals.

The cells are the analytic ``textbook_profile`` (no Mitsuba, ~0.1 s a frame) so the sweeps stay
tiny on a 2-core machine.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bench.pipeline.sweep import engine as sweep
from bench.pipeline.sweep.spec import SweepSpecError, parse_spec_text
from bench.render import scene as scenes
from tests.helpers.cli import laserbench, laserbench_inprocess
from tests.helpers.paths import ROOT

TEXTBOOK = """
scenes = ["textbook_profile"]
extractors = ["cog", "cog[half_width=4]"]
seeds = [0, 1]
[set]
background = 30.0
[grid]
speckle_contrast = [0.0, 0.3]
"""


def spec_of(text: str, tmp_path: Path):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return parse_spec_text(text, path)


# ------------------------------------------------------------------------ overrides and specs


def test_overrides_change_the_frame_and_its_cache_key():
    from bench.pipeline.frames.frame import frame_key, produce_frame

    source = scenes.resolve("textbook_profile")
    plain = produce_frame(source, seed=0)
    brighter = produce_frame(source, seed=0, params={"peak": 240.0})
    assert brighter.meta["overrides"] == {"peak": 240.0}
    assert brighter.frame.mean() > plain.frame.mean()
    assert frame_key(source, seed=0) != frame_key(source, seed=0, params={"peak": 240.0})
    xml = scenes.resolve("profile_target")
    k = frame_key(xml, variant="llvm_ad_mono", seed=0, params={"laser_power": 0.02})
    assert k != frame_key(xml, variant="llvm_ad_mono", seed=0)
    # The scene's own default value is the same frame as no override: same key.
    assert frame_key(xml, variant="llvm_ad_mono", seed=0, params={"laser_power": 0.01}) == frame_key(
        xml, variant="llvm_ad_mono", seed=0
    )


def test_spec_expands_grid_zip_and_seeds(tmp_path):
    spec = spec_of(
        TEXTBOOK.replace("[grid]", "[zip]\npeak = [200.0, 220.0, 240.0]\nsigma_px = [1.5, 2, 2.5]\n[grid]"),
        tmp_path,
    )
    cells = spec.cells()
    assert len(cells) == 2 * 3 * 2  # speckle values x zip rows x seeds
    assert spec.cell_count == len(cells)  # counted from the axes, without expanding them
    assert spec.swept == ("speckle_contrast", "peak", "sigma_px")
    assert spec.parameters == ("speckle_contrast", "peak", "sigma_px", "background")
    assert {(c.params["peak"], c.params["sigma_px"]) for c in cells} == {
        (200.0, 1.5),
        (220.0, 2.0),
        (240.0, 2.5),
    }
    assert all(isinstance(c.params["sigma_px"], float) for c in cells)  # typed from the default
    assert [c.seed for c in cells[:2]] == [0, 1]


@pytest.mark.parametrize(
    "edit, words",
    [
        (("[grid]", "[grdi]"), ["grdi"]),
        (("speckle_contrast =", "speckle_contrats ="), ["speckle_contrats", "textbook_profile"]),
        (("[0.0, 0.3]", '["a", "b"]'), ["speckle_contrast", "number"]),
        (("[0.0, 0.3]", "[]"), ["grid.speckle_contrast", "empty"]),
        (("speckle_contrast = [0.0, 0.3]\n", ""), ["[grid]", "empty"]),
        (("[grid]", "[zip]\npeak = [200.0, 220.0]\nsigma_px = [2.0]\n[grid]"), ["zip", "equal"]),
        (("seeds = [0, 1]", "seeds = [0, -1]"), ["seeds"]),
        (("seeds = [0, 1]", "seeds = 3"), ["seeds"]),
        (('"cog[half_width=4]"', '"nope"'), ["nope", "installed"]),
        (('"cog[half_width=4]"', '"cog[half_width=4"'), ["cog[half_width=4"]),
        (("background = 30.0", "seed = 3"), ["seed"]),
        (("background = 30.0", "speckle_contrast = 0.1"), ["speckle_contrast", "more than one"]),
        (("[set]", "spp = 0\n[set]"), ["spp"]),  # a top-level key the spec does not have
    ],
)
def test_bad_specs_fail_in_one_line_naming_the_key(tmp_path, edit, words):
    old, new = edit
    assert old in TEXTBOOK
    with pytest.raises(SweepSpecError) as info:
        spec_of(TEXTBOOK.replace(old, new), tmp_path)
    message = str(info.value)
    assert "\n" not in message and str(tmp_path / "spec.toml") in message
    for w in words:
        assert w in message, message


def test_spp_is_a_render_setting_checked_for_every_scene(tmp_path):
    spec = spec_of(TEXTBOOK.replace("[set]", "[set]\nspp = 4"), tmp_path)
    assert all(c.params["spp"] == 4 for c in spec.cells())
    with pytest.raises(SweepSpecError, match="spp"):
        spec_of(TEXTBOOK.replace("[set]", "[set]\nspp = 0"), tmp_path)


# ----------------------------------------------------------------------------------- the engine


def normal_rows(rows):
    return [r for r in rows if r["segment"] == "normal"]


def test_sweep_in_process_tables_resume_and_failures(tmp_path, monkeypatch):
    monkeypatch.setenv("LASERBENCH_CACHE", str(tmp_path / "cache"))
    spec = spec_of(TEXTBOOK, tmp_path)
    out = tmp_path / "out"
    summary, rows = sweep.run_sweep(spec, out, workers=0)
    assert summary["cells"] == {"total": 4, "done": 4, "failed": 0, "computed_now": 4, "reused": 0}
    for name in ("sweep.csv", "sweep.parquet", "sweep.json"):
        assert (out / name).is_file()
    # One row per cell x extractor x segment, a column per parameter, seed and every score column.
    assert len(rows) == 4 * 2 * 3
    from bench.metrics.score import SCORE_COLUMNS

    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["scene", "speckle_contrast", "background", "seed"]
    assert set(SCORE_COLUMNS) <= set(header) and {"cell_s", "worker", "cache"} <= set(header)
    keys = {(r["speckle_contrast"], r["seed"], r["extractor"]) for r in normal_rows(rows)}
    assert len(keys) == len(normal_rows(rows)) == 8
    import pyarrow.parquet as pq

    table = pq.read_table(out / "sweep.parquet")
    assert table.num_rows == len(rows) and table.column_names == header
    assert table.schema.field("speckle_contrast").type == "double"
    # Speckle makes cog's error larger (per seed and extractor).
    err = {(r["speckle_contrast"], r["seed"], r["extractor"]): r["mean_abs_px"] for r in normal_rows(rows)}
    for seed in (0, 1):
        assert err[(0.3, seed, "cog")] > err[(0.0, seed, "cog")]
    assert json.loads((out / "sweep.json").read_text())["cells"]["done"] == 4

    # Re-run: nothing computed, same table.
    before = (out / "sweep.csv").read_text()
    again, _ = sweep.run_sweep(spec, out, workers=0)
    assert again["cells"]["computed_now"] == 0 and again["cells"]["reused"] == 4
    assert (out / "sweep.csv").read_text() == before  # the rows come from the stored cell records

    # An interrupted sweep (here: one cell's record gone) computes only what is missing.
    records = sorted((out / sweep.CELLS_DIR).glob("*.json"))
    records[0].unlink()
    resumed, _ = sweep.run_sweep(spec, out, workers=0)
    assert resumed["cells"]["computed_now"] == 1

    # A cell that fails (peak below the background: the scene refuses it) is recorded; the rest go on.
    bad = spec_of(TEXTBOOK.replace("speckle_contrast = [0.0, 0.3]", "peak = [220.0, 10.0]"), tmp_path)
    summary, rows = sweep.run_sweep(bad, tmp_path / "bad", workers=0)
    assert summary["cells"]["failed"] == 2 and summary["cells"]["done"] == 2
    assert all("peak" in f["error"] for f in summary["failed"])
    failed = [r for r in rows if r["status"] == "cell_failed"]
    assert len(failed) == 2 * 2 * 3 and all(r["peak"] == 10.0 and r["error"] for r in failed)
    assert all(
        math.isnan(r["mean_abs_px"]) for r in rows if r["peak"] == 220.0 and r["segment"] == "shadowed"
    )


def test_sweep_report_has_a_band_figure_per_swept_parameter(tmp_path, monkeypatch):
    from bench.reporting.sweep_report import error_vs_parameter, write_sweep_report

    monkeypatch.setenv("LASERBENCH_CACHE", str(tmp_path / "cache"))
    spec = spec_of(TEXTBOOK, tmp_path)
    summary, rows = sweep.run_sweep(spec, tmp_path / "out", workers=0)
    series = error_vs_parameter(rows, "speckle_contrast")
    cog = series["cog"]
    assert list(cog["x"]) == [0.0, 0.3]
    assert (cog["low"] <= cog["mean"]).all() and (cog["mean"] <= cog["high"]).all()
    assert (cog["high"] > cog["low"]).any()  # two seeds: a band, not a line
    pages = write_sweep_report(tmp_path / "out", rows, summary)
    assert (tmp_path / "out" / "figures" / "sweep_error_vs_speckle_contrast.png").is_file()
    assert (tmp_path / "out" / "figures" / "sweep_time_vs_error.png").is_file()
    assert "data:image/png;base64" in pages[0].read_text()


@pytest.mark.slow  # a LocalCluster, a killed worker and its resubmitted cells: ~12 s on 2 cores
def test_local_cluster_survives_a_killed_worker_and_keeps_each_cell_once(tmp_path, monkeypatch):
    """Kill one worker process of a 2-worker LocalCluster after the first result: Dask re-runs its
    task on the other worker and the table has every cell exactly once."""
    monkeypatch.setenv("LASERBENCH_CACHE", str(tmp_path / "cache"))
    spec = spec_of(TEXTBOOK.replace("seeds = [0, 1]", "seeds = [0, 1, 2, 3, 4, 5]"), tmp_path)
    killed = []
    with sweep.dask_client(workers=2) as client:
        pids = client.run(os.getpid)  # worker address -> pid
        assert len(pids) == 2

        def progress(done, total):
            if done >= 1 and not killed:
                pid = sorted(pids.values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        summary, rows = sweep.run_sweep(spec, tmp_path / "out", client=client, on_progress=progress)
    assert killed
    assert summary["cluster"]["machines"][0]["workers"] == 2
    assert summary["cells"]["done"] == 12 and summary["cells"]["failed"] == 0
    keys = [(r["speckle_contrast"], r["seed"], r["extractor"]) for r in normal_rows(rows)]
    assert len(keys) == len(set(keys)) == 12 * 2
    assert len(list((tmp_path / "out" / sweep.CELLS_DIR).glob("*.json"))) == 12


def _dashboard_status(client) -> int:
    """The HTTP status of the client's dashboard page."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(client.dashboard_link, timeout=10) as page:
            return page.status
    except urllib.error.HTTPError as exc:
        return exc.code


@pytest.mark.slow  # the dashboard's web stack: ~2 s of start-up
def test_the_dashboard_is_served_when_asked():
    with sweep.dask_client(workers=1, dashboard=True) as client:
        assert _dashboard_status(client) == 200


def test_workers_render_with_their_own_thread_count(monkeypatch):
    """A one-thread worker renders with one Dr.Jit thread (N workers = N cores, no
    oversubscription); $LASERBENCH_RENDER_THREADS overrides it; outside a worker: Dr.Jit's default."""
    from bench.pipeline.sweep.cell import RENDER_THREADS_ENV, render_threads

    monkeypatch.delenv(RENDER_THREADS_ENV, raising=False)
    assert render_threads() is None
    with sweep.dask_client(workers=1) as client:
        assert client.submit(render_threads, pure=False).result() == 1
        assert _dashboard_status(client) == 404  # no dashboard unless asked (its start-up cost)
    monkeypatch.setenv(RENDER_THREADS_ENV, "3")
    assert render_threads() == 3
    monkeypatch.setenv(RENDER_THREADS_ENV, "two")
    with pytest.raises(ValueError, match=RENDER_THREADS_ENV):
        render_threads()


def test_a_frame_does_not_depend_on_the_render_thread_count():
    """Radiance, counts and truth of the same scene, spp and seed with 1 and 2 Dr.Jit threads are
    identical, so a sweep worker (1 thread) and `laserbench run` (all cores) may share a cache
    entry. Before the render's flush of negligible radiance this case differed by up to 10 counts."""
    import drjit as dr
    import numpy as np

    from bench.pipeline.frames.frame import produce_frame

    source = scenes.resolve("profile_target")
    before = dr.thread_count()
    frames = []
    try:
        for threads in (1, 2):
            dr.set_thread_count(threads)
            frames.append(
                produce_frame(source, spp=4, seed=1, params={"speckle_contrast": 0.2, "laser_power": 0.005})
            )
    finally:
        dr.set_thread_count(before)
    one, two = frames
    np.testing.assert_array_equal(one.laser, two.laser)
    np.testing.assert_array_equal(one.frame, two.frame)
    np.testing.assert_array_equal(one.truth.rows, two.truth.rows)
    np.testing.assert_array_equal(one.truth.state, two.truth.state)


# ---------------------------------------------------------------------------------- the command


@pytest.mark.parametrize(
    "text, word",
    [
        (TEXTBOOK.replace("[grid]", "[grdi]"), "grdi"),
        (TEXTBOOK.replace("[0.0, 0.3]", "[]"), "grid.speckle_contrast"),
        (TEXTBOOK.replace("[0.0, 0.3]", "[0.0, true]"), "speckle_contrast"),
    ],
)
def test_command_refuses_a_bad_spec_in_one_line_and_writes_nothing(tmp_path, text, word):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    rc, out, err = laserbench_inprocess("sweep", path, "--out", tmp_path / "o")
    assert rc == 2 and "Traceback" not in out + err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and word in lines[0], err
    assert not (tmp_path / "o").exists()


def test_command_refuses_an_unreachable_scheduler_and_writes_nothing(tmp_path):
    path = tmp_path / "a.toml"
    path.write_text(TEXTBOOK)
    rc, out, err = laserbench_inprocess(
        "sweep", path, "--out", tmp_path / "o", "--scheduler", "tcp://127.0.0.1:1"
    )
    assert rc == 2 and "Traceback" not in out + err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "tcp://127.0.0.1:1" in lines[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # a LocalCluster of 2 workers (~4.5 s); acceptance/sweep runs experiments on Dask
def test_exposure_experiment_on_dask_equals_in_process():
    """`experiment exposure` is a sweep on the same engine: its cells on a cluster give the same table."""
    from bench.pipeline.experiments.catalog import exposure_experiment
    from bench.pipeline.frames.frame import produce_frame

    frame = produce_frame(scenes.resolve("textbook_profile"), seed=0)
    here = exposure_experiment(frame, ["cog"], factors=[0.5, 1.0, 4.0])
    with sweep.dask_client(workers=2) as client:
        there = exposure_experiment(frame, ["cog"], factors=[0.5, 1.0, 4.0], client=client)
    assert there["exposure"] == here["exposure"]


@pytest.mark.slow  # a local cluster in a child process (~30-60 s on 2 busy cores)
def test_ctrl_c_leaves_complete_records_and_the_rerun_finishes_the_rest(tmp_path):
    import time

    spec = tmp_path / "a.toml"
    spec.write_text(TEXTBOOK.replace("seeds = [0, 1]", f"seeds = {list(range(12))}"))
    out = tmp_path / "out"
    env = {**os.environ, "LASERBENCH_CACHE": str(tmp_path / "cache")}
    env.pop("CI", None)
    command = [sys.executable, "-m", "bench.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    deadline = time.time() + 240
    while time.time() < deadline and len(list((out / sweep.CELLS_DIR).glob("*.json"))) < 3:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    records = list((out / sweep.CELLS_DIR).glob("*.json"))
    assert 3 <= len(records) < 24
    assert all(json.loads(p.read_text())["status"] == "ok" for p in records)  # every record whole
    assert not (out / "sweep.csv").exists() and not (out / "sweep.parquet").exists()
    rc, _, err = laserbench("sweep", spec, "--out", out, "--workers", "1", env=env, timeout=600)
    assert rc == 0, err
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["cells"]["reused"] >= len(records) and summary["cells"]["done"] == 24


def test_projection_moves_the_bottleneck_from_compute_to_the_scheduler():
    from bench.harness.perf_sweep import project

    slow = project(0.5, scheduler_s=0.01, client_s=0.005, entry_bytes=7e5)["machines"]
    assert slow["1"]["bottleneck"] == "compute" and slow["1"]["wall_s"] == pytest.approx(20_000)
    assert slow["64"]["compute_s"] == pytest.approx(10_000 / (64 * 0.5))
    fast = project(10.0, scheduler_s=0.01, client_s=0.005, entry_bytes=7e5)["machines"]
    assert fast["1"]["bottleneck"] == "compute" and fast["64"]["bottleneck"] == "scheduler"
    assert fast["64"]["bottleneck_with_shared_cache"] == "scheduler"  # 63.6 s of NFS < 100 s
    assert (
        project(10.0, 0.001, 0.0005, 7e5)["machines"]["64"]["bottleneck_with_shared_cache"]
        == "shared_cache_fs"
    )


def test_projection_says_where_compute_meets_each_other_limit():
    from bench.harness.perf_sweep import project

    meets = project(10.0, scheduler_s=0.01, client_s=0.005, entry_bytes=7e5)["compute_meets_at_machines"]
    assert meets["scheduler"] == pytest.approx(10.0)  # 10,000 / (m x 10 cells/s) = 100 s at m = 10
    assert meets["client"] == pytest.approx(20.0)


def test_only_a_dask_worker_skips_its_last_garbage_collection(monkeypatch):
    """A worker process registers gc.freeze at exit once (its cluster's close waits for that
    collection); a process running cells in-line keeps its own exit."""
    import gc

    from bench.pipeline.sweep import cell

    registered = []
    monkeypatch.setattr(cell.atexit, "register", registered.append)
    monkeypatch.setattr(cell, "_freeze_registered", cell.threading.Event())
    cell._freeze_gc_at_exit()
    assert gc.freeze not in registered  # not in a Dask worker (imports may register their own)
    monkeypatch.setattr(cell, "_dask_worker", lambda: object())
    cell._freeze_gc_at_exit()
    cell._freeze_gc_at_exit()
    assert registered.count(gc.freeze) == 1

"""The ``sweep`` section of perf.json: the sweep engine's scaling and overhead, measured in one run,
and a projection to large sweeps from those measurements.

``speedup``     the same 24-cell sweep (``laserbench sweep``, a fresh process and a fresh render
                cache each) with 1 and with 2 local workers: wall times and their ratio; again
                with every worker rendering on all cores (Dr.Jit's default thread pool instead of
                one render thread per worker thread), and on the analytic scene. Each run is also
                split by :func:`sweep_phases` (``phases``) into start-up and steady state, from
                the time each cell reached the client (``finished_unix_s`` of its record):
``steady_state`` the default sweep's steady-state throughput (cells/s) with 1 and 2 workers, their
                ratio against :data:`STEADY_TARGET` (the issue's >= 1.8 x on 2 workers), and the
                start-up of each.
``overhead``    the same cells (fresh caches, Mitsuba warmed in both) called directly in this
                process and through a 1-worker ``LocalCluster``, alternating cell by cell, both
                with one render thread: the difference per cell against the cell's own time;
                plus the round trip of an empty Dask task.
``projection``  on paper, a 10,000-cell sweep on 1, 8 and 64 machines of this machine's cores:
                compute, scheduler, client-side writes and a shared cache filesystem, each as a
                wall time from the measured per-cell figures; the largest is the bottleneck.

Start-up and steady state. A run's time splits at its cells' finish times ``t_1 <= ... <= t_n``
(as the client received them) with ``w`` workers:

    start-up   launch -> t_1          interpreter, Dask cluster, Mitsuba import, first kernels, and
                                      the first cell's own compute
    ramp       t_1 -> t_w             the other workers' first cells (each pays its own start-up)
    steady     t_w -> t_n             ``n - w`` cells: throughput = (n - w) / (t_n - t_w)
    tail       t_n -> exit            tables written, cluster closed, interpreter exit

and start-up + ramp + steady + tail = the whole run. The steady window starts at the ``w``-th finish,
not the first: after it every worker has finished a cell, so every worker is past its start-up;
counting from ``t_1`` would credit the second worker's first cell to the window and overstate a
2-worker throughput by (n - 1) / (n - 2) (17 % on the 8 cells of ``--quick``). With 1 worker both
rules agree and the ramp is 0.

The projection's machine pace is the 2-worker steady-state throughput (one worker per core), and
each projected wall time adds the 2-worker run's start-up and ramp (launch to ``t_w``, where the
steady pace begins) once, the machines starting together:
``wall = (start-up + ramp) + max(compute, scheduler, client)``. A pace from whole runs would
charge the start-up again for every 24 cells (8 with ``--quick``).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.pipeline.sweep.cell import RENDER_THREADS_ENV

#: The benchmark's sweep: 6 seeds x 2 speckle contrasts x 2 laser powers = 24 cells.
SPEC = """scenes = ["{scene}"]
extractors = ["cog", "gaussian"]
seeds = [{seeds}]
[set]
spp = {spp}
[grid]
speckle_contrast = [0.0, 0.1]
laser_power = [0.005, 0.01]
"""
#: Shared-cache bandwidth assumed for the projection (1 GbE NFS), bytes/s: an assumption, not measured.
SHARED_FS_BYTES_PER_S = 110e6
PROJECTED_CELLS = 10_000
PROJECTED_MACHINES = (1, 8, 64)
#: The issue's target for the steady-state throughput of 2 workers over 1 worker.
STEADY_TARGET = 1.8


def _noop(x):
    return x


@contextlib.contextmanager
def _one_render_thread():
    """This process's cells render with one Dr.Jit thread, as in a one-thread worker; restored after."""
    import drjit

    before_env, before_threads = os.environ.get(RENDER_THREADS_ENV), drjit.thread_count()
    os.environ[RENDER_THREADS_ENV] = "1"
    try:
        yield
    finally:
        if before_env is None:
            os.environ.pop(RENDER_THREADS_ENV, None)
        else:
            os.environ[RENDER_THREADS_ENV] = before_env
        drjit.set_thread_count(before_threads)


def _write_spec(folder: Path, scene: str, seeds: range, spp: int) -> Path:
    path = folder / "bench.toml"
    path.write_text(SPEC.format(scene=scene, seeds=", ".join(map(str, seeds)), spp=spp))
    return path


def sweep_phases(launched: float, finished: list[float], ended: float, workers: int) -> dict[str, Any]:
    """Split one sweep run into start-up, ramp, steady state and tail (see the module docstring).

    Parameters
    ----------
    launched, ended : float
        Unix s when the command was started and when it exited.
    finished : list of float
        Unix s at which each cell reached the client (any order); ``n`` cells.
    workers : int
        Worker count ``w`` (1 for cells run in the client's process).

    Returns
    -------
    dict
        ``workers``, ``cells`` (n), ``startup_s``, ``ramp_s``, ``steady_s`` (seconds, each >= 0
        for ordered inputs), ``steady_cells`` (n - w), ``steady_cells_per_s`` (None without a
        steady window: n <= w or all its cells at one instant), ``tail_s``, ``whole_s``
        (ended - launched = the sum of the four) and ``whole_cells_per_s`` (n / whole_s).
    """
    t = sorted(finished)
    n, w = len(t), max(int(workers), 1)
    whole = ended - launched
    out: dict[str, Any] = {"workers": w, "cells": n, "whole_s": whole}
    out["whole_cells_per_s"] = n / whole if n and whole > 0 else None
    if not n:
        return {
            **out,
            "startup_s": None,
            "ramp_s": None,
            "steady_s": None,
            "steady_cells": 0,
            "steady_cells_per_s": None,
            "tail_s": None,
        }
    k = min(w, n) - 1  # index of the w-th finish
    steady = t[-1] - t[k]
    return {
        **out,
        "startup_s": t[0] - launched,
        "ramp_s": t[k] - t[0],
        "steady_s": steady,
        "steady_cells": n - 1 - k,
        "steady_cells_per_s": (n - 1 - k) / steady if n - 1 - k > 0 and steady > 0 else None,
        "tail_s": ended - t[-1],
    }


def _cli_sweep(spec: Path, out: Path, cache: Path, workers: int, extra_env: dict | None = None) -> dict:
    """One ``laserbench sweep`` in a fresh process: ``wall_s`` (perf counter) and its :func:`sweep_phases`."""
    from bench.pipeline.sweep.engine import CELLS_DIR

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "LASERBENCH_CACHE": str(cache), "CI": "1", **(extra_env or {})}
    command = [sys.executable, "-m", "bench.cli", "sweep", str(spec), "--out", str(out)]
    command += ["--workers", str(workers), "--no-report"]
    launched, t0 = time.time(), time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, timeout=1800, env=env, cwd=root)
    wall, ended = time.perf_counter() - t0, time.time()
    if proc.returncode != 0:
        raise RuntimeError(f"sweep benchmark failed: {(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    records = [json.loads(p.read_text()) for p in (out / CELLS_DIR).glob("*.json")]
    finished = [r["finished_unix_s"] for r in records if r.get("finished_unix_s") is not None]
    return {"wall_s": wall, "phases": sweep_phases(launched, finished, ended, workers)}


def _speedup(runs: dict[int, dict]) -> dict[str, Any]:
    """The 1- and 2-worker runs of one sweep: whole-run wall times and ratio, phases, steady ratio."""
    a, b = runs[1]["phases"]["steady_cells_per_s"], runs[2]["phases"]["steady_cells_per_s"]
    return {
        "workers_1_s": runs[1]["wall_s"],
        "workers_2_s": runs[2]["wall_s"],
        "ratio": runs[1]["wall_s"] / runs[2]["wall_s"],
        "phases": {str(w): runs[w]["phases"] for w in (1, 2)},
        "steady_ratio": b / a if a and b else None,
    }


def measure_sweep(
    scene: str = "profile_target", *, seeds: int = 6, spp: int = 16, variants: bool = True
) -> dict[str, Any]:
    """Measure the sweep engine (see the module docstring); returns the perf.json section.

    ``seeds`` x 4 cells per sweep (6: the 24-cell sweep); ``variants=False`` skips the
    all-core-render and analytic speed-ups (``perf --quick``).
    """
    from bench.pipeline.sweep import engine as sweep
    from bench.pipeline.sweep.cell import run_cell
    from bench.pipeline.sweep.spec import load_spec

    doc: dict[str, Any] = {"scene": scene, "spp": spp}
    with tempfile.TemporaryDirectory(prefix="laserbench-perf-sweep-") as tmp:
        tmp = Path(tmp)
        spec_path = _write_spec(tmp, scene, range(seeds), spp)
        spec = load_spec(spec_path)
        n = len(spec.cells())
        doc["cells"] = n

        runs = {w: _cli_sweep(spec_path, tmp / f"out{w}", tmp / f"cache{w}", w) for w in (1, 2)}
        doc["speedup"] = _speedup(runs)
        doc["steady_state"] = steady_state(doc["speedup"])
        if variants:
            # The same with every worker's render on all cores (Dr.Jit's default pool): what one
            # render thread per worker thread avoids; and on the analytic scene, whose cells are
            # single-threaded numpy.
            every = {RENDER_THREADS_ENV: str(os.cpu_count() or 1)}
            tc = {w: _cli_sweep(spec_path, tmp / f"oc-{w}", tmp / f"cc-{w}", w, every) for w in (1, 2)}
            doc["speedup_all_core_renders"] = _speedup(tc)
            (tmp / "analytic").mkdir()
            analytic = _write_spec(tmp / "analytic", "textbook_profile", range(seeds), spp).read_text()
            analytic_path = tmp / "analytic" / "bench.toml"
            analytic_path.write_text(
                analytic.replace("laser_power = [0.005, 0.01]", "sigma_px = [1.5, 2.5]").replace(
                    f"spp = {spp}", ""
                )
            )
            ta = {w: _cli_sweep(analytic_path, tmp / f"oa-{w}", tmp / f"ca-{w}", w) for w in (1, 2)}
            doc["speedup_analytic"] = {"scene": "textbook_profile", **_speedup(ta)}

        # Overhead: the same cells, fresh caches, one render thread in both places (as a 1-thread
        # worker renders); Mitsuba, JIT kernels and extractors warmed on a cell outside the sweep
        # (another seed) in both places first. Cell by cell, alternating direct and Dask, so a
        # change of machine speed during the measurement (+-30 % here within minutes) falls on
        # both sides alike; run one after the other, the two halves differed by up to 18 %.
        (tmp / "warm").mkdir()
        warm_spec = load_spec(_write_spec(tmp / "warm", scene, range(100, 101), spp))
        warm = [t for _, t in sweep.sweep_tasks(warm_spec, cache=str(tmp / "cache-warm"))][:1]
        direct_tasks = [t for _, t in sweep.sweep_tasks(spec, cache=str(tmp / "cache-direct"))]
        dask_tasks = [t for _, t in sweep.sweep_tasks(spec, cache=str(tmp / "cache-dask"))]
        direct_cell, dask_cell, via, direct = [], [], [], []
        with sweep.dask_client(workers=1) as client, _one_render_thread():
            run_cell(warm[0])
            client.submit(run_cell, {**warm[0], "cache": str(tmp / "cache-warm2")}, pure=False).result()
            for here, there in zip(direct_tasks, dask_tasks, strict=True):
                t0 = time.perf_counter()
                direct += sweep.run_cells([here], run_cell)
                t1 = time.perf_counter()
                via += sweep.run_cells([there], run_cell, client=client)
                direct_cell.append(t1 - t0)
                dask_cell.append(time.perf_counter() - t1)
            t0 = time.perf_counter()
            client.gather([client.submit(_noop, i, pure=False) for i in range(200)])
            noop_s = (time.perf_counter() - t0) / 200
            t0 = time.perf_counter()
            for i in range(50):
                client.submit(_noop, i, key=f"noop-serial-{i}", pure=False).result()
            roundtrip_s = (time.perf_counter() - t0) / 50
        direct_s, dask_s = sum(direct_cell), sum(dask_cell)
        cell_s = direct_s / n
        per_cell = (dask_s - direct_s) / n
        # Dispatch alone: wall per cell through Dask less the cell's own time inside the worker
        # (free of the run-to-run noise of the cell itself on a shared machine).
        worker_cell_s = sum(r["timings_s"]["cell"] for r in via) / n
        pair_shares = sorted((b - a) / a for a, b in zip(direct_cell, dask_cell, strict=True))
        doc["overhead"] = {
            "direct_s": direct_s,
            "dask_1_worker_s": dask_s,
            "cell_s": cell_s,
            "dask_cell_s_worker_side": worker_cell_s,
            "overhead_per_cell_s": per_cell,
            "overhead_share": per_cell / cell_s,
            "overhead_share_median_pair": pair_shares[len(pair_shares) // 2],
            "dispatch_per_cell_s": dask_s / n - worker_cell_s,
            "dispatch_share": (dask_s / n - worker_cell_s) / worker_cell_s,
            "noop_task_s": noop_s,
            "noop_roundtrip_s": roundtrip_s,
            "failed": sum(r["status"] != "ok" for r in direct + via),
        }

        # Per-cell costs for the projection.
        entries = [p for p in (tmp / "cache-direct").iterdir() if p.is_dir() and len(p.name) == 64]
        entry_bytes = sum(f.stat().st_size for e in entries for f in e.iterdir()) / max(len(entries), 1)
        records = list((tmp / "out1" / sweep.CELLS_DIR).glob("*.json"))
        record_bytes = sum(p.stat().st_size for p in records) / max(len(records), 1)
        store = sweep.CellStore(tmp / "store-test")
        sample = json.loads(records[0].read_text())
        t0 = time.perf_counter()
        for i in range(50):
            store.put({**sample, "key": f"k{i}"})
        client_write_s = (time.perf_counter() - t0) / 50
    # A machine's measured pace: the 2-worker sweep (this machine's 2 cores) in steady state, its
    # start-up added once to the projection; the whole-run pace where there is no steady window.
    two = runs[2]["phases"]
    whole_pace = n / runs[2]["wall_s"]
    machine_cells_per_s = two["steady_cells_per_s"] or whole_pace
    startup_s = two["startup_s"] + two["ramp_s"] if two["steady_cells_per_s"] else 0.0
    doc["per_cell"] = {
        "cell_s": cell_s,
        "machine_cells_per_s": machine_cells_per_s,
        "machine_cells_per_s_whole_run": whole_pace,
        "startup_s": startup_s,
        "cache_entry_bytes": entry_bytes,
        "record_bytes": record_bytes,
        "client_write_s": client_write_s,
        "scheduler_task_s": noop_s,
    }
    doc["projection"] = project(machine_cells_per_s, noop_s, client_write_s, entry_bytes, startup_s=startup_s)
    return doc


def steady_state(speedup: dict[str, Any]) -> dict[str, Any]:
    """The ``steady_state`` summary of one :func:`_speedup` entry: throughput and start-up per worker
    count, the 2-vs-1 steady ratio and whether it meets :data:`STEADY_TARGET` (None: not measured)."""
    ratio = speedup.get("steady_ratio")
    out: dict[str, Any] = {"target_ratio": STEADY_TARGET, "ratio": ratio}
    out["meets"] = None if ratio is None else bool(ratio >= STEADY_TARGET)
    for w, ph in speedup["phases"].items():
        out[f"workers_{w}_cells_per_s"] = ph["steady_cells_per_s"]
        out[f"workers_{w}_startup_s"] = ph["startup_s"]
    return out


def project(
    machine_cells_per_s: float,
    scheduler_s: float,
    client_s: float,
    entry_bytes: float,
    *,
    startup_s: float = 0.0,
) -> dict:
    """Wall time of :data:`PROJECTED_CELLS` cells on each of :data:`PROJECTED_MACHINES` machines.

    Four limits, each a wall time; the sweep takes about the largest: ``compute`` (cells spread
    over the machines, each at the pace measured here with one worker per core), ``scheduler``
    (one task at a time through the scheduler, measured empty-task cost), ``client`` (the
    client writes each cell's record),
    ``shared_cache_fs`` (only if the render cache is on a shared filesystem: every frame written
    to it once, at :data:`SHARED_FS_BYTES_PER_S`). Our default keeps caches local, so the last
    applies only to that option. ``startup_s`` (s, the machines starting together) is added once
    to ``wall_s``; the limits are steady-state times.
    """
    out = {
        "cells": PROJECTED_CELLS,
        "machine_cells_per_s": machine_cells_per_s,
        "startup_s": startup_s,
        "machines": {},
    }
    for m in PROJECTED_MACHINES:
        limits = {
            "compute_s": PROJECTED_CELLS / (m * machine_cells_per_s),
            "scheduler_s": PROJECTED_CELLS * scheduler_s,
            "client_s": PROJECTED_CELLS * client_s,
            "shared_cache_fs_s": PROJECTED_CELLS * entry_bytes / SHARED_FS_BYTES_PER_S,
        }
        local = {k: v for k, v in limits.items() if k != "shared_cache_fs_s"}
        out["machines"][str(m)] = {
            **limits,
            "wall_s": startup_s + max(local.values()),
            "bottleneck": max(local, key=local.get).removesuffix("_s"),
            "bottleneck_with_shared_cache": max(limits, key=limits.get).removesuffix("_s"),
        }
    # Where the bottleneck moves: the machine count at which compute falls to each other limit.
    per_cell = {
        "scheduler": scheduler_s,
        "client": client_s,
        "shared_cache_fs": entry_bytes / SHARED_FS_BYTES_PER_S,
    }
    out["compute_meets_at_machines"] = {
        k: (1.0 / (machine_cells_per_s * v) if v > 0 else None) for k, v in per_cell.items()
    }
    return out


def _num(x, digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def sweep_markdown(section: dict) -> list[str]:
    """perf.md lines for the ``sweep`` section."""
    if "speedup" not in section:
        return []
    command = section.get("command", "laserbench perf")
    lines = [f"## Sweep engine: {section['scene']}, {section['cells']} cells, spp {section['spp']}\n"]
    lines.append(
        f"Measured by `{command}` (`laserbench perf`: 24 cells and every variant; `--quick`: 8 cells, "
        "the default sweep only): each sweep a `laserbench sweep` in a fresh process with a fresh "
        "render cache. Steady state from the time each cell reached the client (`finished_unix_s` "
        "in its record): start-up = launch to the first finished cell (its compute included), ramp = "
        "to the w-th (every worker past its first cell), steady = (n - w) cells over the w-th to the "
        "last finish, tail = last finish to exit; the four add up to the whole run.\n"
    )
    rows = [("one render thread per worker thread (default)", section["speedup"])]
    rows += [("every worker renders on all cores", section.get("speedup_all_core_renders"))]
    rows += [("analytic scene", section.get("speedup_analytic"))]
    rows = [(label, r) for label, r in rows if r]
    lines.append(
        "| sweep | 1 worker s | 2 workers s | speed-up | steady speed-up |\n"
        "| --- | ---: | ---: | ---: | ---: |"
    )
    for label, r in rows:
        lines.append(
            f"| {label} | {r['workers_1_s']:.1f} | {r['workers_2_s']:.1f} | {r['ratio']:.2f} x | "
            f"{_num(r.get('steady_ratio'), 2)} x |"
        )
    phased = [(label, r) for label, r in rows if r.get("phases")]
    if phased:
        lines.append(
            "\n| sweep | workers | start-up s | ramp s | steady s | steady cells | steady cells/s | "
            "tail s | whole s |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        )
        for label, r in phased:
            for w, p in r["phases"].items():
                lines.append(
                    f"| {label} | {w} | {_num(p['startup_s'])} | {_num(p['ramp_s'])} | "
                    f"{_num(p['steady_s'])} | {p['steady_cells']} | {_num(p['steady_cells_per_s'], 3)} | "
                    f"{_num(p['tail_s'])} | {_num(p['whole_s'])} |"
                )
    st = section.get("steady_state")
    if st:
        verdict = {True: "meets", False: "misses", None: "not measured"}[st["meets"]]
        one, two = st["workers_1_cells_per_s"], st["workers_2_cells_per_s"]
        lines.append(
            f"\nSteady state, 2 workers against 1: {_num(st['ratio'], 2)} x "
            f"({_num(two, 3)} against {_num(one, 3)} cells/s; target ≥ {st['target_ratio']:g} x: "
            f"**{verdict}**). Start-up {_num(st['workers_1_startup_s'])} s with 1 worker, "
            f"{_num(st['workers_2_startup_s'])} s with 2.\n"
        )
    o = section["overhead"]
    lines.append(
        f"\nDask against direct calls: {o['direct_s']:.1f} s direct, {o['dask_1_worker_s']:.1f} s through a "
        f"1-worker cluster, cell by cell in turn ({100 * o['overhead_share']:+.1f} % of a "
        f"{o['cell_s']:.2f} s cell; median pair {100 * o.get('overhead_share_median_pair', 0.0):+.1f} %); "
        "dispatch alone (wall per cell less the cell's time in the worker) "
        f"{1e3 * o['dispatch_per_cell_s']:.1f} ms = "
        f"{100 * o['dispatch_share']:.1f} %; an empty task {1e3 * o['noop_task_s']:.1f} ms.\n"
    )
    proj = section["projection"]
    lines.append(
        f"Projection of {proj['cells']:,} cells: a machine's pace {proj['machine_cells_per_s']:.3f} cells/s "
        "(the 2-worker steady state), wall = start-up and ramp of the 2-worker run "
        f"({proj.get('startup_s', 0.0):.1f} s, once) + the largest limit.\n"
    )
    lines.append(
        "| machines | compute s | scheduler s | client s | shared cache FS s | wall s | bottleneck |"
    )
    lines.append("| ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for m, r in proj["machines"].items():
        lines.append(
            f"| {m} | {r['compute_s']:.0f} | {r['scheduler_s']:.0f} | {r['client_s']:.0f} | "
            f"{r['shared_cache_fs_s']:.0f} | {r['wall_s']:.0f} | {r['bottleneck']} "
            f"(shared cache: {r['bottleneck_with_shared_cache']}) |"
        )
    meets = proj.get("compute_meets_at_machines", {})
    if meets:
        lines.append(
            "\nCompute falls to the other limits at about "
            + ", ".join(f"{v:.0f} machines ({k})" for k, v in meets.items() if v)
            + "."
        )
    return lines + [""]

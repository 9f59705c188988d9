"""The ``sweep`` section of perf.json: the sweep engine's scaling and overhead, measured in one run,
and a projection to large sweeps from those measurements.

``speedup``     the same 24-cell sweep (``laserbench sweep``, a fresh process and a fresh render
                cache each) with 1 and with 2 local workers: wall times and their ratio; again
                with every worker rendering on all cores (Dr.Jit's default thread pool instead of
                one render thread per worker thread), and on the analytic scene.
``overhead``    the same cells (fresh caches, Mitsuba warmed in both) called directly in this
                process and through a 1-worker ``LocalCluster``, alternating cell by cell, both
                with one render thread: the difference per cell against the cell's own time;
                plus the round trip of an empty Dask task.
``projection``  on paper, a 10,000-cell sweep on 1, 8 and 64 machines of this machine's cores:
                compute, scheduler, client-side writes and a shared cache filesystem, each as a
                wall time from the measured per-cell figures; the largest is the bottleneck.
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


def _cli_sweep(spec: Path, out: Path, cache: Path, workers: int, extra_env: dict | None = None) -> float:
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "LASERBENCH_CACHE": str(cache), "CI": "1", **(extra_env or {})}
    command = [sys.executable, "-m", "bench.cli", "sweep", str(spec), "--out", str(out)]
    command += ["--workers", str(workers), "--no-report"]
    t0 = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, timeout=1800, env=env, cwd=root)
    if proc.returncode != 0:
        raise RuntimeError(f"sweep benchmark failed: {(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    return time.perf_counter() - t0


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

        wall = {w: _cli_sweep(spec_path, tmp / f"out{w}", tmp / f"cache{w}", w) for w in (1, 2)}
        doc["speedup"] = {"workers_1_s": wall[1], "workers_2_s": wall[2], "ratio": wall[1] / wall[2]}
        if variants:
            # The same with every worker's render on all cores (Dr.Jit's default pool): what one
            # render thread per worker thread avoids; and on the analytic scene, whose cells are
            # single-threaded numpy.
            every = {RENDER_THREADS_ENV: str(os.cpu_count() or 1)}
            tc = {w: _cli_sweep(spec_path, tmp / f"oc-{w}", tmp / f"cc-{w}", w, every) for w in (1, 2)}
            doc["speedup_all_core_renders"] = {
                "workers_1_s": tc[1],
                "workers_2_s": tc[2],
                "ratio": tc[1] / tc[2],
            }
            (tmp / "analytic").mkdir()
            analytic = _write_spec(tmp / "analytic", "textbook_profile", range(seeds), spp).read_text()
            analytic_path = tmp / "analytic" / "bench.toml"
            analytic_path.write_text(
                analytic.replace("laser_power = [0.005, 0.01]", "sigma_px = [1.5, 2.5]").replace(
                    f"spp = {spp}", ""
                )
            )
            ta = {w: _cli_sweep(analytic_path, tmp / f"oa-{w}", tmp / f"ca-{w}", w) for w in (1, 2)}
            doc["speedup_analytic"] = {
                "scene": "textbook_profile",
                "workers_1_s": ta[1],
                "workers_2_s": ta[2],
                "ratio": ta[1] / ta[2],
            }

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
    # A machine's measured pace: the 2-worker sweep (this machine's 2 cores), start-up included.
    machine_cells_per_s = n / wall[2]
    doc["per_cell"] = {
        "cell_s": cell_s,
        "machine_cells_per_s": machine_cells_per_s,
        "cache_entry_bytes": entry_bytes,
        "record_bytes": record_bytes,
        "client_write_s": client_write_s,
        "scheduler_task_s": noop_s,
    }
    doc["projection"] = project(machine_cells_per_s, noop_s, client_write_s, entry_bytes)
    return doc


def project(machine_cells_per_s: float, scheduler_s: float, client_s: float, entry_bytes: float) -> dict:
    """Wall time of :data:`PROJECTED_CELLS` cells on each of :data:`PROJECTED_MACHINES` machines.

    Four limits, each a wall time; the sweep takes about the largest: ``compute`` (cells spread
    over the machines, each at the pace measured here with one worker per core), ``scheduler``
    (one task at a time through the scheduler, measured empty-task cost), ``client`` (the
    client writes each cell's record),
    ``shared_cache_fs`` (only if the render cache is on a shared filesystem: every frame written
    to it once, at :data:`SHARED_FS_BYTES_PER_S`). Our default keeps caches local, so the last
    applies only to that option.
    """
    out = {"cells": PROJECTED_CELLS, "machine_cells_per_s": machine_cells_per_s, "machines": {}}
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
            "wall_s": max(local.values()),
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


def sweep_markdown(section: dict) -> list[str]:
    """perf.md lines for the ``sweep`` section."""
    if "speedup" not in section:
        return []
    lines = [f"## Sweep engine: {section['scene']}, {section['cells']} cells, spp {section['spp']}\n"]
    rows = [("one render thread per worker thread (default)", section["speedup"])]
    rows += [("every worker renders on all cores", section.get("speedup_all_core_renders"))]
    rows += [("analytic scene", section.get("speedup_analytic"))]
    lines.append("| sweep | 1 worker s | 2 workers s | speed-up |\n| --- | ---: | ---: | ---: |")
    for label, r in rows:
        if r:
            lines.append(
                f"| {label} | {r['workers_1_s']:.1f} | {r['workers_2_s']:.1f} | {r['ratio']:.2f} x |"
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
    lines.append("| machines | compute s | scheduler s | client s | shared cache FS s | bottleneck |")
    lines.append("| ---: | ---: | ---: | ---: | ---: | --- |")
    for m, r in section["projection"]["machines"].items():
        lines.append(
            f"| {m} | {r['compute_s']:.0f} | {r['scheduler_s']:.0f} | {r['client_s']:.0f} | "
            f"{r['shared_cache_fs_s']:.0f} | {r['bottleneck']} "
            f"(shared cache: {r['bottleneck_with_shared_cache']}) |"
        )
    meets = section["projection"].get("compute_meets_at_machines", {})
    if meets:
        lines.append(
            "\nCompute falls to the other limits at about "
            + ", ".join(f"{v:.0f} machines ({k})" for k, v in meets.items() if v)
            + "."
        )
    return lines + [""]

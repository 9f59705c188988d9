"""One cell of a scene sweep, as a worker runs it: frame through the render cache, every extractor
(isolated as in ``laserbench run``), scores.

:func:`run_cell` takes and returns plain picklable dicts, so the same function runs in-process,
in a Dask worker on this machine or on another one. It never raises for a cell's own failure
(a bad parameter value, a render error): the failure comes back as ``status: "failed"`` with a
one-line ``error``, so one bad cell never stops the sweep.
"""

from __future__ import annotations

import atexit
import gc
import math
import os
import platform
import threading
import time
from typing import Any

from bench import settings
from bench.errors import one_line

#: Extractor runners of this process, one per (thread, extractor names): workers reuse them
#: across cells (a runner's isolated plugin processes start once), and a runner is not shared
#: between threads.
_RUNNERS: dict[tuple, Any] = {}
_RUNNERS_LOCK = threading.Lock()

#: Environment variable: Dr.Jit render threads per process running cells, overriding the default
#: below (e.g. 2 on a worker that runs one cell at a time on a 2-core machine).
RENDER_THREADS_ENV = settings.RENDER_THREADS


def render_threads() -> int | None:
    """Dr.Jit render threads for this process's cells, or None for Dr.Jit's default (every core).

    ``$LASERBENCH_RENDER_THREADS`` when set; else, inside a Dask worker, the worker's own thread
    count. That is Dask's convention for code with its own thread pool: a worker thread is one
    core's share (its nanny likewise starts workers with ``OMP_NUM_THREADS=1``), so N one-thread
    workers use N cores and do not oversubscribe them. With Dr.Jit's default instead, one worker's
    render already took both cores of this machine and a second worker added 1.1x, not 2x.
    The frame does not depend on the choice (``bench.render.radiance.flush_negligible``: the same
    radiance, counts and truth with 1 and 2 threads), so sweep cells and ``laserbench run`` share
    cache entries.
    """
    threads = settings.render_threads()  # raises, naming the variable, for a bad value
    if threads is not None:
        return threads
    worker = _dask_worker()
    return None if worker is None else max(1, int(worker.state.nthreads))


def _dask_worker():
    """The Dask worker this process runs cells for, or None outside one."""
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError, AttributeError):  # not in a Dask worker
        return None


_freeze_registered = threading.Event()


def _freeze_gc_at_exit() -> None:
    """In a Dask worker process: skip the interpreter's last garbage collection at exit.

    It walks everything the cells left (Mitsuba, scenes, numba: 0.25-0.4 s) to free memory the
    OS takes back anyway, and the cluster's close waits for it. Only in a worker, which exists
    for the cells: a process running cells in-line keeps its own exit.
    """
    if not _freeze_registered.is_set() and _dask_worker() is not None:
        _freeze_registered.set()
        atexit.register(gc.freeze)


def _apply_render_threads() -> None:
    threads = render_threads()
    if threads is not None:
        import drjit

        if drjit.thread_count() != threads:
            drjit.set_thread_count(threads)


def worker_name() -> str:
    """Where a cell ran: host and process id."""
    return f"{platform.node()}:{os.getpid()}"


def cell_task(cell, *, extractors, variant: str | None, cache: str | None, key: str) -> dict:
    """The picklable task of a :class:`bench.pipeline.sweep.spec.Cell`."""
    return {
        "key": key,
        "scene": cell.scene,
        "params": {k: v for k, v in cell.params.items() if k != "spp"},
        "spp": cell.params.get("spp"),
        "seed": cell.seed,
        "extractors": list(extractors),
        "variant": variant,
        "cache": cache,
    }


def worker_runner(names):
    """This thread's extractor runner for ``names``, started on first use and kept for later cells."""
    names = tuple(names)
    from bench.pipeline.isolation.runner import ExtractorRunner

    slot = (threading.get_ident(), names)
    with _RUNNERS_LOCK:
        if not _RUNNERS:
            atexit.register(_close_runners)
        if slot not in _RUNNERS:
            _RUNNERS[slot] = ExtractorRunner(list(names))
        return _RUNNERS[slot]


def _close_runners() -> None:
    """Close and drop this process's runners while the interpreter is still whole (a runner left
    to the garbage collector at shutdown complains on stderr)."""
    with _RUNNERS_LOCK:
        for runner in _RUNNERS.values():
            runner.close()
        _RUNNERS.clear()


def run_cell(task: dict) -> dict:
    """Run one sweep cell.

    Parameters
    ----------
    task : dict
        From :func:`cell_task`: ``key``, ``scene``, ``params`` (typed overrides), ``spp``,
        ``seed``, ``extractors`` (specs), ``variant``, ``cache`` (folder, or None for this
        machine's default).

    Returns
    -------
    dict
        ``key``, ``status`` ("ok"/"failed"), ``error`` (one line or None), ``rows`` (score rows,
        ``extractor`` = the spec as written), ``timings_s`` (``frame``, ``render``, ``truth``,
        ``extract``, ``cell``), ``cache`` ("hit"/"miss"), ``worker`` (host:pid).
    """
    from bench.pipeline.frames import cached_frames
    from bench.pipeline.frames import render_cache as cache
    from bench.pipeline.jobs import suite
    from bench.render import scene as scenes

    t0 = time.perf_counter()
    result = {"key": task["key"], "worker": worker_name(), "rows": [], "cache": None, "error": None}
    timings = {}
    try:
        _freeze_gc_at_exit()
        _apply_render_threads()
        source = scenes.resolve(task["scene"])
        root = cache.cache_dir(task.get("cache"))
        frame, content_key, hit = cached_frames.scene_frame(
            source,
            root=root,
            variant=task.get("variant"),
            spp=task.get("spp"),
            seed=task["seed"],
            params=task.get("params") or {},
        )
        timings["frame"] = time.perf_counter() - t0
        made = frame.meta.get("timings_s", {})
        timings["render"] = 0.0 if hit else made.get("render", math.nan)
        timings["truth"] = 0.0 if hit else made.get("truth", math.nan)
        t1 = time.perf_counter()
        specs = list(task["extractors"])
        # As in `laserbench run`: memoised results by the frame's content key, else the runner.
        result["rows"], _ = suite.score_frame(
            frame, specs, lambda: worker_runner(specs), source.name, frame_key=content_key, cache_root=root
        )
        timings["extract"] = time.perf_counter() - t1
        result.update(status="ok", cache="hit" if hit else "miss")
    except Exception as exc:  # the cell's own failure: recorded, the sweep goes on
        result.update(status="failed", error=f"{type(exc).__name__}: {one_line(str(exc))}")
    timings["cell"] = time.perf_counter() - t0
    result["timings_s"] = timings
    return result

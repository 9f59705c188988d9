"""One cell of a scene sweep, as a worker runs it: frame through the render cache, every extractor
(isolated as in ``laserbench run``), scores.

:func:`run_cell` takes and returns plain picklable dicts, so the same function runs in-process,
in a Dask worker on this machine or on another one. It never raises for a cell's own failure
(a bad parameter value, a render error): the failure comes back as ``status: "failed"`` with a
one-line ``error``, so one bad cell never stops the sweep.
"""

from __future__ import annotations

import atexit
import math
import os
import platform
import threading
import time
from typing import Any

#: Extractor runners of this process, one per (thread, extractor names): workers reuse them
#: across cells (a runner's isolated plugin processes start once), and a runner is not shared
#: between threads.
_RUNNERS: dict[tuple, Any] = {}
_RUNNERS_LOCK = threading.Lock()

#: Environment variable, opt-in: Dr.Jit render threads per process running cells (default: Dr.Jit's,
#: one per core). Not the default for local clusters although 2 workers x 1 thread was faster here:
#: Dr.Jit's frames differ in the last bits with the thread count (same scene, spp and seed), so a
#: sweep would no longer reproduce `laserbench run`'s frame for the same cache key.
RENDER_THREADS_ENV = "LASERBENCH_RENDER_THREADS"
_threads_set = False


def _apply_render_threads() -> None:
    global _threads_set
    value = os.environ.get(RENDER_THREADS_ENV, "")
    if _threads_set or not value.isdigit() or int(value) < 1:
        return
    import drjit

    drjit.set_thread_count(int(value))
    _threads_set = True


def worker_name() -> str:
    """Where a cell ran: host and process id."""
    return f"{platform.node()}:{os.getpid()}"


def cell_task(cell, *, extractors, variant: str | None, cache: str | None, key: str) -> dict:
    """The picklable task of a :class:`bench.pipeline.sweep_spec.Cell`."""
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
    from bench.pipeline.runner import ExtractorRunner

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
    from bench.pipeline import cache, cached_frames, suite
    from bench.render import scene as scenes

    _apply_render_threads()
    t0 = time.perf_counter()
    result = {"key": task["key"], "worker": worker_name(), "rows": [], "cache": None, "error": None}
    timings = {}
    try:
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
        result.update(status="failed", error=f"{type(exc).__name__}: {scenes.one_line(str(exc))}")
    timings["cell"] = time.perf_counter() - t0
    result["timings_s"] = timings
    return result

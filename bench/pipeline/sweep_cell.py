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
import statistics
import threading
import time
from typing import Any

from bench.pipeline import score

#: Extractor runners of this process, one per (thread, extractor names): workers reuse them
#: across cells (a runner's isolated plugin processes start once), and a runner is not shared
#: between threads.
_RUNNERS: dict[tuple, Any] = {}
_RUNNERS_LOCK = threading.Lock()
#: Timed calls per extractor and cell (median reported), as in the main job but fewer: a sweep
#: has many cells.
TIMING_REPEATS = 3


#: Environment variable, opt-in: Dr.Jit render threads per process running cells (default: Dr.Jit's,
#: one per core). ``1`` suits a machine shared by as many workers as it has cores.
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


def frame_from_cache(source, *, spp, seed, variant, params, root):
    """(frame, frame key, "hit"/"miss", seconds): the cached frame, else rendered and stored."""
    from bench.pipeline import cache
    from bench.pipeline.frame import frame_key, produce_frame

    t0 = time.perf_counter()
    key = frame_key(source, variant=variant, spp=spp, seed=seed, params=params)
    frame = cache.load(key, root=root)
    if frame is not None:
        return frame, key, "hit", time.perf_counter() - t0
    frame = produce_frame(source, spp=spp, seed=seed, variant=variant, params=params)
    try:
        cache.store(key, frame, root=root)
    except OSError:  # an unwritable cache costs speed, not results
        pass
    return frame, key, "miss", time.perf_counter() - t0


def _timed_run(runner, name: str, image, level, params: dict, repeats: int = TIMING_REPEATS):
    """(status, rows or None, median ms over ``repeats`` calls); the first call of a fresh worker
    also pays one-off costs (imports, compiled-kernel loading), which the median leaves out."""
    outcome = runner.run(name, image, saturation_level=level, params=params or None)
    times = [outcome.seconds]
    while outcome.status == "ok" and len(times) < repeats:
        again = runner.run(name, image, saturation_level=level, params=params or None)
        if again.status != "ok":
            break
        times.append(again.seconds)
    finite = sorted(t for t in times if math.isfinite(t))
    ms = 1e3 * statistics.median(finite) if finite else math.nan
    return outcome.status, (outcome.result.rows if outcome.status == "ok" else None), ms


def score_extractors(frame, specs, *, scene_name: str, frame_key: str | None, cache_root) -> list[dict]:
    """Score rows (:data:`bench.pipeline.score.SCORE_COLUMNS`, ``extractor`` = the spec as written)
    of every extractor spec on one frame; unchanged results come from the results cache."""
    from bench.pipeline import results_cache
    from extractors.registry import parse_spec

    parsed = [(text, *parse_spec(text)) for text in specs]
    names = tuple(dict.fromkeys(name for _, name, _ in parsed))
    level = frame.meta.get("full_scale")
    rows = []
    for text, name, params in parsed:
        key = results_cache.result_key(frame_key, name, params) if frame_key else None
        hit = results_cache.load(cache_root, key)
        if hit is not None:
            status, line, ms = hit
        else:
            status, line, ms = _timed_run(worker_runner(names), name, frame.frame, level, params)
            results_cache.store(cache_root, key, status, line, ms)
        rows += score.score_line(
            frame.truth,
            line,
            frame.calibration,
            scene=scene_name,
            extractor=text,
            status=status,
            ms_per_frame=ms,
        )
    return rows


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
        ``key``, ``status`` ("ok"/"failed"), ``error`` (one line or None), ``rows`` (score rows),
        ``timings_s`` (``frame``, ``render``, ``truth``, ``extract``, ``cell``), ``cache``
        ("hit"/"miss"), ``worker`` (host:pid).
    """
    from bench.pipeline import cache
    from bench.render import scene as scenes

    _apply_render_threads()
    t0 = time.perf_counter()
    result = {"key": task["key"], "worker": worker_name(), "rows": [], "cache": None, "error": None}
    timings = {}
    try:
        source = scenes.resolve(task["scene"])
        root = cache.cache_dir(task.get("cache"))
        frame, fkey, hit, timings["frame"] = frame_from_cache(
            source,
            spp=task.get("spp"),
            seed=task["seed"],
            variant=task.get("variant"),
            params=task.get("params") or {},
            root=root,
        )
        made = frame.meta.get("timings_s", {})
        timings["render"] = made.get("render", math.nan) if hit == "miss" else 0.0
        timings["truth"] = made.get("truth", math.nan) if hit == "miss" else 0.0
        t1 = time.perf_counter()
        result["rows"] = score_extractors(
            frame, task["extractors"], scene_name=source.name, frame_key=fkey, cache_root=root
        )
        timings["extract"] = time.perf_counter() - t1
        result.update(status="ok", cache=hit)
    except Exception as exc:  # the cell's own failure: recorded, the sweep goes on
        result.update(status="failed", error=f"{type(exc).__name__}: {scenes.one_line(str(exc))}")
    timings["cell"] = time.perf_counter() - t0
    result["timings_s"] = timings
    return result

"""Performance harness: run time against error, cost growth, and the physical limit.

The measurements live in one module per thing measured (``perf_extractors``: throughput, Pareto,
growth; ``perf_crlb``: the physical limit; ``perf_render``: renders; ``perf_pipeline``: the scan and
the main job; ``perf_common``: parameters and figure helpers); this module runs them in one go,
writes ``perf.json`` and compares two runs. ``perf.md`` and the plots are drawn by
``bench.reporting.perf_report``.

:func:`run_perf` measures, in one run (so every ratio compares figures taken side by side):

throughput
    ms per 640 x 480 frame of each extractor on the synthetic frame of :mod:`bench.harness.extractor_speed`
    (uint8, and the same frame as 12-bit data in uint16), and ``floor_ratio``: that time over one
    memory pass ``frame.sum(axis=0)`` over the same frame, timed right before it.
pareto
    Per scene and extractor, RMS row error on the ``normal`` and ``saturated`` segments against ms
    per frame (run through :class:`bench.pipeline.isolation.runner.ExtractorRunner`), with the Pareto front.
crlb
    The Cramér–Rao bound (:mod:`bench.model.crlb`) of the row on flat belt columns, and each
    extractor's efficiency: the row's std over re-exposures (speckle off, geometry frozen) over
    the bound's std. With speckle on, the speckle-limited uncertainty beside the measured std.
render
    Render convergence (spp vs Monte Carlo row error vs time, :mod:`bench.harness.perf_render`), full
    frame vs laser band, cold (fresh process, empty Dr.Jit kernel cache) vs first call in a
    process vs warm vs a cached frame loaded from :mod:`bench.pipeline.frames.render_cache`.
scan
    Frames per second of :func:`bench.pipeline.jobs.scan.run_scan` (band, per-frame cache) against the naive
    path (``full_frame=True``), with both paths' height errors, and where each cold scan's time
    goes (``breakdown``: render, truth, the rest; the truth's share against its 15 % target).
main_job
    ``laserbench run`` of the Mitsuba scene in fresh processes: cold (new render cache) then warm
    (everything cached), and the ratio.
sweep
    The sweep engine with 1 and 2 workers, whole runs and split into start-up and steady state
    (cells/s, the 2-vs-1 ratio against 1.8), Dask's overhead, and a many-machine projection
    (:mod:`bench.harness.perf_sweep`).
growth
    Time against image width, height and number of scan frames, with log-log slopes.

Every timed figure keeps its spread (min / median / max over repeats) in ``perf.json`` under
``figures`` so :func:`compare` can tell a change from run-to-run noise.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import fileio
from bench.harness.perf_common import (
    DETERMINISTIC_TOLERANCE,
    FULL,
    GROWTH_EXTRACTORS,
    QUICK,
    SECTIONS,
    PerfParams,
    _figure,
    _num,
    _ratio_figure,
)
from bench.harness.perf_crlb import measure_crlb
from bench.harness.perf_extractors import measure_growth, measure_pareto, measure_throughput
from bench.harness.perf_pipeline import measure_main_job, measure_scan
from bench.harness.perf_render import measure_render
from bench.metrics.pareto import pareto_front

__all__ = [
    "FULL",
    "QUICK",
    "PerfParams",
    "compare",
    "load_perf",
    "measure_main_job",
    "parameter_differences",
    "pareto_front",
    "run_perf",
]

# ----------------------------------------------------------------------------------------- run


def _trusted_names() -> list[str]:
    from extractors import registry

    return [n for n in registry.available() if registry.is_trusted(n)]


def run_perf(
    out: str | os.PathLike,
    *,
    quick: bool = False,
    scenes: Sequence[str] = ("profile_target", "textbook_profile"),
    extractors: Sequence[str] | None = None,
    frames: int | None = None,
    sections: Iterable[str] = SECTIONS,
    params: PerfParams | None = None,
    progress: Callable[[str], None] | None = None,
    report: Callable[[Path, dict], list[str]] | None = None,
) -> dict[str, Any]:
    """Run the harness and write ``perf.json`` into ``out`` (and, through ``report``, the rest).

    Parameters
    ----------
    out : path
        Output folder (created).
    quick : bool
        Use :data:`QUICK` instead of :data:`FULL` (ignored when ``params`` is given).
    scenes : sequence of str
        Scene names or paths; the first Mitsuba scene also gives the render and scan figures.
    extractors : sequence of str or None
        Extractors (default: every trusted, i.e. built-in, one).
    frames : int or None
        Overrides ``params.scan_frames``.
    sections : iterable of str
        Subset of :data:`SECTIONS` to run.
    params : PerfParams or None
    progress : callable(str) or None
        Told the stage being measured.
    report : callable(out, doc) -> list of plot paths, or None
        Draws ``perf.md`` and the plots (``bench.reporting.perf_report.write_perf_report``; passed
        in, because the reporting layer sits above this one).

    Returns
    -------
    dict
        The document written to ``perf.json``.
    """
    from bench.pipeline.frames.frame import produce_frame, versions
    from bench.pipeline.jobs.suite import git_commit, machine
    from bench.render import scene as scene_mod

    t_start = time.perf_counter()
    params = params or (QUICK if quick else FULL)
    if frames is not None:
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 3:
            raise ValueError(f"frames must be an int >= 3, got {frames!r}")
        params = dataclasses.replace(params, scan_frames=frames)
    sections = tuple(sections)
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise ValueError(f"sections: unknown {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    names = list(extractors) if extractors is not None else _trusted_names()
    if not names:
        raise ValueError("extractors: none to measure")
    say = progress or (lambda message: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sources = [scene_mod.resolve(s) for s in scenes]
    timings: dict[str, float] = {}
    doc: dict[str, Any] = {
        "format": 1,
        "quick": bool(quick),
        "machine": machine(),
        "commit": git_commit(),
        "versions": versions(),
        "parameters": {
            **dataclasses.asdict(params),
            "scenes": [s.name for s in sources],
            "extractors": names,
        },
    }

    def stage(name):
        say(name)
        timings[name] = time.perf_counter()

    def done(name):
        timings[name] = time.perf_counter() - timings[name]

    from extractors import registry

    # Third-party plugins run only crash-isolated (runner); direct timing is for the built-ins.
    direct = [n for n in names if registry.is_trusted(n)]
    throughput = []
    if "throughput" in sections:
        stage("throughput")
        throughput = measure_throughput(direct, params)
        done("throughput")

    frames_by_scene: dict[str, Any] = {}
    loaded: dict[str, Any] = {}
    first_render: dict[str, float] = {}
    needs_frames = {"pareto", "crlb", "render"} & set(sections)
    if needs_frames:
        stage("frames")
        for src in sources:
            frame = produce_frame(src)
            frames_by_scene[src.name] = frame
            if src.kind != "analytic":
                first_render[src.name] = float(frame.meta["timings_s"]["render"])
                loaded[src.name] = scene_mod.load(src)
        done("frames")
    mitsuba_scene = next((s for s in sources if s.kind != "analytic"), None)

    if {"pareto", "crlb"} & set(sections):
        from bench.pipeline.isolation.runner import ExtractorRunner

        with ExtractorRunner(names) as runner:
            if "pareto" in sections:
                stage("pareto")
                doc["pareto"] = measure_pareto(frames_by_scene, names, runner)
                done("pareto")
            if "crlb" in sections:
                stage("crlb")
                doc["crlb"] = measure_crlb(frames_by_scene, names, runner, params, loaded)
                done("crlb")

    if "render" in sections:
        if mitsuba_scene is None:
            doc["render"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("render")
            n = mitsuba_scene.name
            doc["render"] = measure_render(n, loaded[n], frames_by_scene[n], params, first_render.get(n))
            done("render")

    scan = None
    if "scan" in sections:
        if mitsuba_scene is None:
            doc["scan"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("scan")
            scan = measure_scan(mitsuba_scene, params.scan_frames)
            doc["scan"] = {**scan, "command": _command(quick, frames)}
            done("scan")

    if "main_job" in sections:
        if mitsuba_scene is None:
            doc["main_job"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("main_job")
            doc["main_job"] = measure_main_job(mitsuba_scene.name)
            done("main_job")

    if "sweep" in sections:
        if mitsuba_scene is None:
            doc["sweep"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            from bench.harness.perf_sweep import measure_sweep

            stage("sweep")
            doc["sweep"] = measure_sweep(mitsuba_scene.name, seeds=2 if quick else 6, variants=not quick)
            doc["sweep"]["command"] = _command(quick, None)
            done("sweep")

    if "growth" in sections:
        stage("growth")
        doc["growth"] = measure_growth([n for n in GROWTH_EXTRACTORS if n in direct], params, scan)
        done("growth")

    doc["reference_scene"] = sources[0].name
    doc["extractors"] = _extractor_entries(throughput, doc, names, sources[0].name)
    doc["figures"] = _figures(doc, throughput)
    doc["stage_seconds"] = timings
    doc["total_seconds"] = time.perf_counter() - t_start
    say("writing")
    if report is not None:
        doc["plots"] = report(out, doc)
    fileio.write_json(out / "perf.json", _public(doc))
    return _public(doc)


def _command(quick: bool, frames: int | None) -> str:
    """The command line that measures a section of this run (quoted in perf.md)."""
    return "laserbench perf" + (" --quick" if quick else "") + (f" --frames {frames}" if frames else "")


def _public(obj):
    """Drop private sample lists (keys starting with ``_``) from nested dicts."""
    if isinstance(obj, dict):
        return {k: _public(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list):
        return [_public(v) for v in obj]
    return obj


def _extractor_entries(throughput, doc, names, reference) -> list[dict[str, Any]]:
    """The ``extractors`` list: throughput per dtype, errors and efficiency on the reference scene (uint8)."""
    pareto = {p["extractor"]: p for p in doc.get("pareto", {}).get(reference, {}).get("points", [])}
    bound = {e["extractor"]: e for e in doc.get("crlb", {}).get(reference, {}).get("extractors", [])}
    timed = {(t["name"], t["dtype"]): t for t in throughput}
    dtypes = sorted({t["dtype"] for t in throughput}, key=lambda d: d != "uint8") or ["uint8"]
    out = []
    for dtype in dtypes:
        for name in names:
            t = timed.get((name, dtype), {})
            scored = dtype == "uint8"  # the scenes are 8-bit: errors belong to the uint8 entry
            out.append(
                {
                    "name": name,
                    "dtype": dtype,
                    "ms_per_frame": _num(t.get("ms_per_frame")),
                    "floor_ms": _num(t.get("floor_ms")),
                    "floor_ratio": _num(t.get("floor_ratio")),
                    "target": t.get("target"),
                    "passed": t.get("passed"),
                    "profiles_per_s": _num(t.get("profiles_per_s")),
                    "scene": reference if scored else None,
                    "rms_normal_px": pareto.get(name, {}).get("rms_normal_px") if scored else None,
                    "rms_saturated_px": pareto.get(name, {}).get("rms_saturated_px") if scored else None,
                    "crlb_ratio": bound.get(name, {}).get("ratio") if scored else None,
                }
            )
    return out


def _figures(doc, throughput) -> dict[str, dict[str, Any]]:
    """Every comparable figure with its spread, keyed ``section/.../name``."""
    fig: dict[str, dict[str, Any]] = {}
    for t in throughput:
        key = f"throughput/{t['name']}/{t['dtype']}"
        fig[f"{key}/ms_per_frame"] = _figure(t["_ms"], "ms")
        fig[f"{key}/floor_ratio"] = _ratio_figure(t["_ms"], t["_floor_ms"])
    for scene_name, sec in doc.get("pareto", {}).items():
        for p in sec["points"]:
            for k in ("rms_normal_px", "rms_saturated_px"):
                fig[f"pareto/{scene_name}/{p['extractor']}/{k}"] = _figure(
                    [p[k]] if p[k] is not None else [], "px", "error"
                )
    for scene_name, sec in doc.get("crlb", {}).items():
        for e in sec.get("extractors", []):
            fig[f"crlb/{scene_name}/{e['extractor']}/ratio"] = _figure(
                [e["ratio"]] if e["ratio"] else [], "x", "ratio"
            )
    r = doc.get("render", {})
    if "full_s" in r:
        fig["render/full_frame_s"] = _figure(r["full_s"], "s")
        if r.get("band_s"):
            fig["render/band_s"] = _figure(r["band_s"], "s")
            fig["render/full_over_band"] = _ratio_figure(r["full_s"], r["band_s"])
        for mode, samples in r["cached_load_s"].items():
            fig[f"render/cached_load_{mode}_s"] = _figure(samples, "s")
        for row in r["convergence"]["rows"]:
            fig[f"render/convergence/spp{row['spp']}/seconds"] = _figure(row["seconds_all"], "s")
            fig[f"render/convergence/spp{row['spp']}/mc_sigma_px"] = _figure(
                [row["mc_sigma_px"]], "px", "error"
            )
        for mode in ("cold_process", "fresh_process"):
            if "first_render_s" in r[mode]:
                fig[f"render/{mode}_first_render_s"] = _figure([r[mode]["first_render_s"]], "s")
    s = doc.get("scan", {})
    if "seconds" in s:
        fig["scan/seconds"] = _figure([s["seconds"]], "s")
        fig["scan/naive_seconds"] = _figure([s["naive_seconds"]], "s")
        fig["scan/ms_per_frame"] = _figure([1e3 * x for x in s.get("_per_frame_s", [])], "ms")
        fig["scan/mean_abs_mm"] = _figure([s["mean_abs_mm"]], "mm", "error")
        fig["scan/naive_mean_abs_mm"] = _figure([s["naive_mean_abs_mm"]], "mm", "error")
        band = (s.get("breakdown") or {}).get("band")
        if band:
            for k in ("render_s", "truth_s"):
                if band[k] is not None:
                    fig[f"scan/band_{k}"] = _figure([band[k]], "s")
    w = doc.get("sweep", {})
    for workers, ph in (w.get("speedup") or {}).get("phases", {}).items():
        fig[f"sweep/workers_{workers}/startup_s"] = _figure([ph["startup_s"]], "s")
        if ph["steady_cells_per_s"]:
            # Seconds per steady-state cell, so that larger is slower like every other timed figure.
            fig[f"sweep/workers_{workers}/steady_s_per_cell"] = _figure([1.0 / ph["steady_cells_per_s"]], "s")
    m = doc.get("main_job", {})
    if "speedup" in m:
        fig["main_job/cold_s"] = _figure([m["cold_s"]], "s")
        fig["main_job/warm_s"] = _figure([m["warm_s"]], "s")
    for axis in ("width", "height"):
        for name, g in doc.get("growth", {}).get(axis, {}).items():
            for p in g["points"]:
                fig[f"growth/{axis}/{name}/{p['size']}/ms"] = _figure(p["_ms"], "ms")
    return fig


# ---------------------------------------------------------------------------------------- compare


def load_perf(path: str | os.PathLike) -> dict[str, Any]:
    """A ``perf.json`` document from the file or a folder holding one (ValueError with one line)."""
    p = Path(path)
    if p.is_dir():
        p = p / "perf.json"
    if not p.is_file():
        raise ValueError(f"{str(path)!r} is neither a perf.json file nor a folder holding one")
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{str(p)!r} is not readable JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("figures"), dict):
        raise ValueError(f"{str(p)!r} has no 'figures' (not a laserbench perf.json)")
    return doc


def _significant(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool | None:
    """The rule of :data:`SIGNIFICANCE_RULE`; None when it cannot judge."""
    if old.get("value") is None or new.get("value") is None:
        return None
    if old.get("kind", "time") != "time" and new.get("kind", "time") != "time":
        scale = max(abs(old["value"]), abs(new["value"]), 1e-300)
        return abs(new["value"] - old["value"]) > DETERMINISTIC_TOLERANCE * scale
    if min(old.get("n", 0), new.get("n", 0)) < 2:
        return None
    return bool(new["min"] > old["max"] or new["max"] < old["min"])


def compare(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per common figure: old and new medians, ratio NEW / OLD, its range and significance.

    Parameters
    ----------
    old, new : dict
        ``perf.json`` documents (or any dicts with a ``figures`` mapping of :func:`_figure` dicts).

    Returns
    -------
    list of dict
        ``figure``, ``unit``, ``old``, ``new``, ``ratio``, ``ratio_min``, ``ratio_max``,
        ``significant`` (True / False / None = not judged), in figure-name order; figures present
        in only one document have None for the other side.
    """
    fo, fn = old.get("figures", {}), new.get("figures", {})
    out = []
    for key in sorted(set(fo) | set(fn)):
        a, b = fo.get(key), fn.get(key)
        row = {"figure": key, "unit": (a or b).get("unit"), "old": None, "new": None, "ratio": None}
        row.update({"ratio_min": None, "ratio_max": None, "significant": None})
        if a:
            row["old"] = a.get("value")
        if b:
            row["new"] = b.get("value")
        if a and b and a.get("value") and b.get("value") is not None:
            row["ratio"] = b["value"] / a["value"]
            if a.get("min") and a.get("max") and b.get("min") is not None:
                row["ratio_min"] = b["min"] / a["max"]
                row["ratio_max"] = b["max"] / a["min"]
            row["significant"] = _significant(a, b)
        out.append(row)
    return out


def parameter_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Names of the ``parameters`` (repeats, seeds, spp, frames, ...) that differ between two runs."""
    a, b = old.get("parameters", {}) or {}, new.get("parameters", {}) or {}
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))

"""The performance report: ``perf.md``, the plots, the one-line summary, and ``perf compare``'s table.
Reads a perf document (``bench.harness.perf``); measures nothing. The plots are drawn by
:mod:`bench.reporting.perf_plots`."""

from __future__ import annotations

import math
import os
import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import fileio, markdown
from bench.harness.perf_common import CRLB_TARGET, DETERMINISTIC_TOLERANCE

# ----------------------------------------------------------------------------------------- report


def _f(x, digits: int = 3, suffix: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x}{suffix}"
    return f"{x:.{digits}f}{suffix}"


#: Table columns holding text (left-aligned); every other column but the first is numeric.
_TEXT_HEADERS = frozenset({"dtype", "target", "note", "points", "ratio range", "significant", "unit", "path"})


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    numeric = [i for i, h in enumerate(header) if i and h not in _TEXT_HEADERS]
    return markdown.table(header, rows, numeric=numeric)


SIGNIFICANCE_RULE = (
    "`laserbench perf compare OLD NEW` gives NEW / OLD per figure (medians). A timed figure keeps "
    "its min, median and max over repeats; its change is **significant** only when the two ranges "
    "do not overlap, i.e. the ratio's own range [min_new / max_old, max_new / min_old] excludes 1 "
    "(both runs need at least 2 samples; a figure timed once is never called significant). Error "
    "and efficiency figures come from fixed seeds and are deterministic on one machine: any change "
    f"beyond a relative {DETERMINISTIC_TOLERANCE:g} is significant."
)


def perf_markdown(doc: Mapping[str, Any]) -> str:
    """The human-readable report ``perf.md``."""
    p = doc["parameters"]
    m = doc["machine"]
    lines = [
        "# Performance: run time against error\n",
        f"Machine `{m.get('node')}` ({m.get('machine')}, {m.get('cpus')} CPUs, {m.get('system')}), commit "
        f"`{doc.get('commit')}`, {'quick' if doc.get('quick') else 'full'} run in "
        f"{doc.get('total_seconds', 0):.0f} s. "
        f"Repeats: {p['repeats']} timed calls per extractor, {p['floor_repeats']} memory passes, "
        f"{p['crlb_seeds']} re-exposures on up to {p['crlb_columns']} flat columns, spp {list(p['spps'])} "
        f"(reference {p['reference_spp']}, MC seeds {list(p['mc_seeds'])}), {p['render_repeats']} timed "
        "renders, "
        f"{p['scan_frames']} scan frames, {p['growth_repeats']} calls per growth size. "
        "Versions: " + ", ".join(f"{k} {v}" for k, v in doc["versions"].items()) + ".\n",
    ]
    ex = doc.get("extractors", [])
    if any(e["ms_per_frame"] is not None for e in ex):
        ref = doc.get("reference_scene")
        lines.append("## Extractor throughput and error\n")
        lines.append(
            "Time per 640 x 480 frame on the synthetic frame of `bench/model/line_frames.py` "
            "(uint8; uint16 holds the same frame x 16 as 12-bit data), median of the repeats, extractor "
            "called directly. `x floor` = "
            "that time over one memory pass `frame.sum(axis=0)` over the same frame, timed just before. "
            f"Errors and efficiency are on `{ref}` (uint8 rows): RMS of extracted minus true row on the "
            "normal "
            "and saturated segments, and `x CRLB` (see below). The speed targets are set for the uint8 "
            "frame here and for a 2048 x 1088 12-bit one (`laserbench perf extractors --width 2048 "
            "--height 1088 --bits 12`), not for this frame at 12 bits, whose memory pass (~0.1 ms) "
            "leaves the per-call cost most of the time.\n"
        )
        rows = []
        for e in ex:
            target = "" if e["target"] is None else f"≤ {e['target']:g} ({'pass' if e['passed'] else 'FAIL'})"
            rows.append(
                [
                    e["name"],
                    e["dtype"],
                    _f(e["ms_per_frame"]),
                    _f(e["floor_ratio"], 2),
                    target,
                    _f(e["profiles_per_s"], 0),
                    _f(e["rms_normal_px"]),
                    _f(e["rms_saturated_px"]),
                    _f(e["crlb_ratio"], 2),
                ]
            )
        lines.append(
            _table(
                [
                    "extractor",
                    "dtype",
                    "ms/frame",
                    "x floor",
                    "target",
                    "profiles/s",
                    "rms normal px",
                    "rms sat. px",
                    "x CRLB",
                ],
                rows,
            )
        )
    for scene_name, sec in doc.get("pareto", {}).items():
        lines.append(f"## Time against error: {scene_name}\n")
        lines.append(
            "ms per frame through the extractor runner on the scene's frame (median of 5) against RMS row "
            "error; "
            "`*` marks the Pareto front (no other extractor is both faster and more accurate) of each "
            "segment. "
            f"Fronts: normal {', '.join(sec['front_normal']) or '–'}; saturated "
            f"{', '.join(sec['front_saturated']) or '–'}.\n"
        )
        rows = []
        for pt in sec["points"]:
            n = pt["extractor"]
            rows.append(
                [
                    n,
                    _f(pt["ms_per_frame"]),
                    _f(pt["rms_normal_px"]) + (" *" if n in sec["front_normal"] else ""),
                    _f(pt["rms_saturated_px"]) + (" *" if n in sec["front_saturated"] else ""),
                    _f(pt["mean_abs_normal_mm"], 4),
                    _f(None if pt["valid_saturated"] is None else 100 * pt["valid_saturated"], 1, " %"),
                ]
            )
        lines.append(
            _table(
                [
                    "extractor",
                    "ms/frame",
                    "rms normal px",
                    "rms saturated px",
                    "mean abs normal mm",
                    "valid saturated",
                ],
                rows,
            )
        )
    if doc.get("crlb"):
        lines.append("## The physical limit (Cramér–Rao bound)\n")
        lines.append(
            "On flat belt columns a pixel-integrated Gaussian line (amplitude a, centre r0, sigma c, "
            "background b) "
            "is fitted to the noise-free counts; the bound is the r0 element of the inverse Fisher matrix "
            "with "
            "per-pixel variance gain² (electrons + read²) + 1/12 count² (`bench/model/crlb.py`), nuisance "
            "parameters "
            "estimated (`known`: a, c, b known). The frame's radiance is re-exposed with fresh shot and "
            "read noise "
            "per seed, speckle off, geometry frozen; `x CRLB` = the row's std over seeds (averaged as rms "
            "over "
            "columns) over the bound's std; `rms/CRLB` uses the error against the true row instead (bias "
            "included). "
            "With speckle on (fresh pattern per seed) the std is shown beside the speckle-limited "
            "uncertainty "
            "C λ / (2π sin u′) on the sensor (δz = C λ / (2π sin u sin θ) in depth). "
            f"Target: the best extractor ≤ {CRLB_TARGET:g} x CRLB.\n"
        )
        for scene_name, sec in doc["crlb"].items():
            if "skipped" in sec:
                lines.append(f"**{scene_name}**: skipped ({sec['skipped']}).\n")
                continue
            best = min((e for e in sec["extractors"] if e["ratio"]), key=lambda e: e["ratio"], default=None)
            verdict = "–"
            if best is not None:
                passed = "pass" if best["ratio"] <= CRLB_TARGET else "FAIL"
                verdict = f"{best['extractor']} {best['ratio']:.2f} x ({passed})"
            geo = ""
            if "sin_theta" in sec:
                geo = (
                    f" Geometry: sin u = {sec['sin_u']:.4f}, θ = {sec['theta_deg']:.1f}°, "
                    f"δz = {_f(sec['speckle_depth_geometric_mm'], 4)} mm."
                )
            lines.append(
                f"**{scene_name}**: {sec['columns']} columns, {sec['seeds']} seeds; fitted a = "
                f"{sec['line_amplitude_counts']:.1f} "
                f"counts, c = {sec['line_sigma_px']:.3f} px, b = {sec['background_counts']:.1f} counts (fit "
                "residual "
                f"{100 * sec['fit_residual']:.2f} % of a). CRLB std {sec['crlb_std_px']:.4f} px (known "
                "nuisance "
                f"{sec['crlb_known_std_px']:.4f} px). Speckle C = {sec['speckle_contrast']:g}: limit "
                f"{sec['speckle_row_px']:.4f} px on the sensor, {_f(sec['speckle_depth_mm'], 4)} mm in depth "
                f"(sensitivity {sec['height_sensitivity_px_per_mm']:.3f} px/mm).{geo} Best: {verdict}.\n"
            )
            rows = [
                [
                    e["extractor"],
                    _f(e["std_px"], 4),
                    _f(e["ratio"], 2),
                    _f(e["rms_truth_px"], 4),
                    _f(e["ratio_rms_truth"], 2),
                    _f(e.get("speckle_std_px"), 4),
                    _f(100 * e["detect_rate"], 1, " %"),
                ]
                for e in sec["extractors"]
            ]
            lines.append(
                _table(
                    [
                        "extractor",
                        "std px",
                        "x CRLB",
                        "rms truth px",
                        "rms/CRLB",
                        "std speckle on px",
                        "detected",
                    ],
                    rows,
                )
            )
    r = doc.get("render", {})
    if "full_s" in r:
        conv = r["convergence"]
        lines.append(f"## Rendering: {r['scene']}\n")
        lines.append(
            f"Convergence: each spp rendered with seeds {list(p['mc_seeds'])}; the noise-free frame's `cog` "
            "rows on "
            f"the normal segment against those of a {conv['reference_spp']}-spp reference (robust sigma, "
            "outliers > 0.5 px "
            f"counted apart); the sensor-noise floor (row std over {p['noise_seeds']} noise seeds) is "
            f"{conv['sensor_noise_std_px']:.4f} px.\n"
        )
        rows = [
            [
                str(row["spp"]),
                _f(row["mc_sigma_px"], 4),
                _f(row["mc_sigma_px"] / conv["sensor_noise_std_px"], 2),
                _f(100 * row["outlier_share"], 2, " %"),
                _f(row["seconds"]),
            ]
            for row in conv["rows"]
        ]
        lines.append(_table(["spp", "MC sigma px", "/ sensor noise", "outliers", "s/frame"], rows))
        band = r.get("band_s")
        cold, fresh = r["cold_process"], r["fresh_process"]
        rows = [
            ["full frame, warm", _f(statistics.median(r["full_s"])), f"{r['spp']} spp, 640 x 480"],
            [
                "band only, warm",
                _f(statistics.median(band)) if band else "–",
                f"rows {r['band_rows']}, background not rendered" if band else "no band",
            ],
            [
                "first render in this process",
                _f(r.get("first_call_in_process_s")),
                "kernel cache on disk may be warm",
            ],
            [
                "fresh process, warm kernel cache",
                _f(fresh.get("first_render_s")),
                f"second call {_f(fresh.get('second_render_s'))} s; process {_f(fresh.get('process_s'), 1)} "
                "s",
            ],
            [
                "fresh process, empty kernel cache (cold)",
                _f(cold.get("first_render_s")),
                f"second call {_f(cold.get('second_render_s'))} s; process {_f(cold.get('process_s'), 1)} s",
            ],
        ]
        for mode, samples in r["cached_load_s"].items():
            rows.append(
                [
                    f"cached frame ({mode}), bench.pipeline.frames.render_cache.load",
                    _f(statistics.median(samples), 4),
                    "no render",
                ]
            )
        lines.append("\n" + _table(["render", "s/frame", "note"], rows))
    s = doc.get("scan", {})
    if "seconds" in s:
        lines.append(f"## Scan: {s['scene']}\n")
        lines.append(
            f"`run_scan` with `{s['extractor']}`, {s['frames']} frames, both paths warmed first; whole "
            "calls timed "
            "(scene load included). Band: only the laser band rendered and searched, per-frame cache empty; "
            "cached: the same scan again (all hits); naive: `full_frame=True`.\n"
        )
        rows = [
            [
                "band",
                _f(s["seconds"], 2),
                _f(s["frames_per_s"], 2),
                "1.00",
                _f(s["mean_abs_mm"], 4),
                _f(s["coverage"], 4),
            ],
            [
                "cached",
                _f(s["cached_seconds"], 2),
                _f(s["cached_frames_per_s"], 2),
                _f(s["seconds"] / s["cached_seconds"], 2),
                _f(s["mean_abs_mm"], 4),
                _f(s["coverage"], 4),
            ],
            [
                "naive",
                _f(s["naive_seconds"], 2),
                _f(s["naive_frames_per_s"], 2),
                _f(s["seconds"] / s["naive_seconds"], 2),
                _f(s["naive_mean_abs_mm"], 4),
                _f(s["naive_coverage"], 4),
            ],
        ]
        lines.append(_table(["path", "s", "frames/s", "speed vs band", "mean abs mm", "coverage"], rows))
        lines.append(
            f"\nThe band path is {s['speedup']:.2f} x faster than the naive path over whole calls, "
            f"{_f(s.get('steady_speedup'), 2)} x per frame in steady state (frames 2..{s['frames']}: "
            f"{_f(s.get('steady_seconds'), 2)} s against {_f(s.get('naive_steady_seconds'), 2)} s). "
            f"Peak threshold {s['threshold_counts']:g} counts on both paths (the naive path searches whole "
            "columns, where the default noise threshold reads ambient-lit shadow edges as lines).\n"
        )
        lines += scan_breakdown_markdown(s)
        if any((s.get("errors") or {}).values()):
            lines.append(f"Failures: {s['errors']}.\n")
    m = doc.get("main_job", {})
    if "speedup" in m or "error" in m:
        lines.append(f"## Main job: {m['scene']}\n")
        if "error" in m:
            lines.append(f"Failed: {m['error']}\n")
        else:
            lines.append(
                f"`laserbench run {m['scene']} --extractors {m['extractor']}` in a fresh process, twice with "
                f"one new render cache: cold {m['cold_s']:.2f} s (render, truth, extraction, report), warm "
                f"{m['warm_s']:.2f} s (everything from the caches, no Mitsuba import): "
                f"{m['speedup']:.1f} x.\n"
            )
    g = doc.get("growth", {})
    if g.get("width") or g.get("frames"):
        lines.append("## Cost growth\n")
        lines.append(
            "Log-log slope of time against image width (480 rows; the speed frame tiled), height (640 "
            "columns; "
            "background rows added or the frame cropped) and scan frames (expected ≈ 1; fixed per-call costs "
            "pull small sizes up and the slope down).\n"
        )
        rows = []
        for axis in ("width", "height"):
            for name, series in g.get(axis, {}).items():
                pts = ", ".join(f"{q['size']}: {q['ms']:.2f}" for q in series["points"])
                rows.append(
                    [
                        f"{name} vs {axis}",
                        _f(series["slope"], 2),
                        _f(series.get("slope_large"), 2),
                        pts + " ms",
                    ]
                )
        if g.get("frames"):
            fr = g["frames"]
            rows.append(
                [
                    "scan vs frames",
                    _f(fr["slope"], 2),
                    "",
                    f"{fr['frames'][-1]} frames after the first: {fr['seconds'][-1]:.2f} s",
                ]
            )
        lines.append(_table(["series", "slope", "slope, 3 largest", "points"], rows))
    if doc.get("sweep"):
        from bench.harness.perf_sweep import sweep_markdown

        lines += sweep_markdown(doc["sweep"])
    lines.append("## Comparing runs\n")
    lines.append(SIGNIFICANCE_RULE + "\n")
    if doc.get("plots"):
        lines.append("## Plots\n")
        lines += [f"![{Path(q).stem}]({q})\n" for q in doc["plots"]]
    return "\n".join(lines)


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def scan_breakdown_markdown(s: Mapping[str, Any]) -> list[str]:
    """perf.md lines: where the timed cold scans' time went (``scan.breakdown``), and the truth's share."""
    parts = [(path, b) for path, b in (s.get("breakdown") or {}).items() if b]
    if not parts:
        return []
    command = s.get("command", "laserbench perf")
    lines = [
        f"Where the cold scans' time goes (`ScanResult.timings`, measured by `{command}`; "
        f"`laserbench perf`: 200 frames, `--quick`: 20). On the frame loop's thread: render, truth "
        "(its ray casts, before each frame's render) and other (scene load, probe, cache writes waited "
        "for, range image, scores) add up to the total. Overlapped, on the writer thread: "
        "extraction and cloud-to-mesh (share of the total each).\n"
    ]
    header = ["path", "mode", "total s", "render", "truth", "other", "extract"]
    header.append("cloud-to-mesh")
    rows = []
    for path, b in parts:
        sh = b["shares"]
        cells = [
            f"{_f(b[k], 2)} s ({_pct(sh[k])})" if b[k] is not None else "–"
            for k in ("render_s", "truth_s", "other_s", "extract_s", "cloud_to_mesh_s")
        ]
        rows.append([path, str(b["render_mode"]), _f(b["total_s"], 2), *cells])
    lines.append(markdown.table(header, rows, numeric=range(2, len(header))))
    band = (s.get("breakdown") or {}).get("band")
    if band and band.get("truth_share") is not None:
        verdict = "meets" if band["truth_meets"] else "misses"
        frames = f"{s['frames']}-frame " if s.get("frames") else ""
        lines.append(
            f"\nThe truth's share of the cold {band['render_mode']} {frames}scan: "
            f"{_pct(band['truth_share'])} (target ≤ {100 * band['truth_share_target']:g} % on the "
            f"built-in scenes: **{verdict}**). The truth is cast a batch of frames at a time, so a "
            "short scan carries more of a batch's fixed cost per frame than a long one.\n"
        )
    return lines


def write_perf_report(out: Path, doc: Mapping[str, Any]) -> list[str]:
    """Draw the plots and ``perf.md`` of a perf document into ``out``; returns the plot paths."""
    from bench.reporting.perf_plots import write_plots

    plots = write_plots(Path(out), doc)
    fileio.write_text(Path(out) / "perf.md", perf_markdown({**doc, "plots": plots}))
    return plots


def summary_line(doc: Mapping[str, Any], out: str | os.PathLike) -> str:
    """One line for the terminal: where the report is and the headline ratios."""
    parts = []
    for e in doc.get("extractors", []):
        if e["dtype"] == "uint8" and e["target"] is not None and e["floor_ratio"] is not None:
            parts.append(f"{e['name']} {e['floor_ratio']:.2f}x floor")
    ratios = [e["crlb_ratio"] for e in doc.get("extractors", []) if e.get("crlb_ratio")]
    if ratios:
        parts.append(f"best {min(ratios):.2f}x CRLB")
    scan = doc.get("scan", {})
    if "speedup" in scan:
        parts.append(f"scan {scan['speedup']:.1f}x naive")
    main_job = doc.get("main_job", {})
    if "speedup" in main_job:
        parts.append(f"warm run {main_job['speedup']:.1f}x cold")
    return f"{Path(out) / 'perf.md'}: " + ("; ".join(parts) or "written")


def compare_markdown(
    rows: Sequence[Mapping[str, Any]], *, only_significant: bool = False, differing: Sequence[str] = ()
) -> str:
    """A Markdown table of :func:`compare` rows (significant changes marked, rule stated below).

    ``differing``: parameter names that differ between the runs (see :func:`parameter_differences`);
    named in a warning, because error figures of different seeds or spp differ without any change.
    """
    body = []
    for r in rows:
        if only_significant and not r["significant"]:
            continue
        mark = {True: "**yes**", False: "no", None: "–"}[r["significant"]]
        spread = "" if r["ratio_min"] is None else f"{r['ratio_min']:.3f} .. {r['ratio_max']:.3f}"
        body.append(
            [
                r["figure"],
                _f(r["old"], 4),
                _f(r["new"], 4),
                r["unit"] or "",
                _f(r["ratio"], 3),
                spread,
                mark,
            ]
        )
    n_sig = sum(1 for r in rows if r["significant"])
    warning = ""
    if differing:
        warning = (
            f"Warning: the runs used different parameters ({', '.join(differing)}); error figures are "
            "only comparable between runs of the same parameters.\n\n"
        )
    return (
        warning
        + _table(["figure", "old", "new", "unit", "new/old", "ratio range", "significant"], body)
        + f"\n{n_sig} of {len(rows)} figures changed significantly. {SIGNIFICANCE_RULE}\n"
    )

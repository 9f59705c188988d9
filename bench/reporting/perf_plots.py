"""The plots of the performance report (matplotlib Agg PNGs beside ``perf.md``), one per section
of the perf document that is present. Drawn by :func:`bench.reporting.perf_report.write_perf_report`."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio
from bench.harness.perf_common import CRLB_TARGET

__all__ = ["write_plots"]


def _slope_text(slope: float | None) -> str:
    """A log-log slope for a legend (as ``perf.md`` prints it: 2 decimals, "–" when unknown)."""
    return "–" if slope is None or not math.isfinite(slope) else f"{slope:.2f}"


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    fileio._write_bytes_atomic(path, buf.getvalue())


def write_plots(out: Path, doc: Mapping[str, Any]) -> list[str]:
    """Matplotlib (Agg) PNGs of the sections present; returns their file names."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    written = []
    ex = [e for e in doc.get("extractors", []) if e["floor_ratio"] is not None]
    if ex:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        names = sorted({e["name"] for e in ex})
        for k, dtype in enumerate(sorted({e["dtype"] for e in ex})):
            vals = {e["name"]: e["floor_ratio"] for e in ex if e["dtype"] == dtype}
            ax.bar(
                np.arange(len(names)) + 0.4 * k - 0.2, [vals.get(n, np.nan) for n in names], 0.4, label=dtype
            )
        for n, t in ((e["name"], e["target"]) for e in ex if e["target"] and e["dtype"] == "uint8"):
            i = names.index(n)
            ax.hlines(t, i - 0.45, i + 0.45, colors="k", linestyles="--")
        ax.set_xticks(range(len(names)), names, rotation=30)
        ax.set_yscale("log")
        ax.set_ylabel("time / memory pass")
        ax.set_title("Extractor throughput (dashed: target)")
        ax.legend()
        _save(fig, out / "throughput.png")
        plt.close(fig)
        written.append("throughput.png")
    if doc.get("pareto"):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
        for ax, seg in zip(axes, ("normal", "saturated"), strict=True):
            for (scene_name, sec), marker in zip(doc["pareto"].items(), "os^v", strict=False):
                pts = [q for q in sec["points"] if q["ms_per_frame"] and q[f"rms_{seg}_px"]]
                ax.scatter(
                    [q["ms_per_frame"] for q in pts],
                    [q[f"rms_{seg}_px"] for q in pts],
                    marker=marker,
                    label=scene_name,
                )
                for q in pts:
                    ax.annotate(q["extractor"], (q["ms_per_frame"], q[f"rms_{seg}_px"]), fontsize=7)
                front = [next(q for q in pts if q["extractor"] == n) for n in sec[f"front_{seg}"]]
                if front:
                    ax.step(
                        [q["ms_per_frame"] for q in front],
                        [q[f"rms_{seg}_px"] for q in front],
                        where="post",
                        alpha=0.6,
                    )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("ms per frame")
            ax.set_ylabel(f"RMS error, {seg} segment (px)")
            ax.set_title(f"{seg}: Pareto front (steps)")
            ax.legend(fontsize=8)
        _save(fig, out / "pareto.png")
        plt.close(fig)
        written.append("pareto.png")
    if doc.get("crlb"):
        secs = {k: v for k, v in doc["crlb"].items() if "extractors" in v}
        if secs:
            fig, ax = plt.subplots(figsize=(8, 3.5))
            names = [e["extractor"] for e in next(iter(secs.values()))["extractors"]]
            width = 0.8 / len(secs)
            for k, (scene_name, sec) in enumerate(secs.items()):
                vals = {e["extractor"]: e["ratio"] or np.nan for e in sec["extractors"]}
                ax.bar(
                    np.arange(len(names)) + width * (k - (len(secs) - 1) / 2),
                    [vals[n] for n in names],
                    width,
                    label=scene_name,
                )
            ax.axhline(CRLB_TARGET, color="k", ls="--", lw=1)
            ax.axhline(1.0, color="grey", lw=1)
            ax.set_xticks(range(len(names)), names, rotation=30)
            ax.set_yscale("log")
            ax.set_ylabel("row std / CRLB std")
            ax.set_title(f"Efficiency against the Cramér–Rao bound (dashed: {CRLB_TARGET:g} x)")
            ax.legend(fontsize=8)
            _save(fig, out / "crlb.png")
            plt.close(fig)
            written.append("crlb.png")
    r = doc.get("render", {})
    if "convergence" in r:
        conv = r["convergence"]
        fig, ax = plt.subplots(figsize=(6, 4))
        spp = [row["spp"] for row in conv["rows"]]
        ax.loglog(spp, [row["mc_sigma_px"] for row in conv["rows"]], "o-", label="MC row sigma (cog)")
        ax.axhline(conv["sensor_noise_std_px"], color="k", ls="--", label="sensor-noise floor")
        ax.set_xlabel("spp")
        ax.set_ylabel("row error (px)")
        ax2 = ax.twinx()
        ax2.loglog(spp, [row["seconds"] for row in conv["rows"]], "s:", color="C1", label="s / frame")
        ax2.set_ylabel("s per frame")
        ax.legend(loc="upper center", fontsize=8)
        ax2.legend(loc="upper right", fontsize=8)
        ax.set_title(f"Render convergence: {conv['scene']}")
        _save(fig, out / "render_convergence.png")
        plt.close(fig)
        written.append("render_convergence.png")
    g = doc.get("growth", {})
    if g.get("width") or g.get("frames"):
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
        for ax, axis in zip(axes[:2], ("width", "height"), strict=True):
            for name, series in g.get(axis, {}).items():
                ax.loglog(
                    [q["size"] for q in series["points"]],
                    [q["ms"] for q in series["points"]],
                    "o-",
                    label=f"{name} (slope {_slope_text(series['slope'])})",
                )
            sizes = [q["size"] for series in g.get(axis, {}).values() for q in series["points"]]
            if sizes:
                ax.minorticks_off()
                ax.set_xticks(sorted(set(sizes)), [str(v) for v in sorted(set(sizes))])
            ax.set_xlabel(f"image {axis} (px)")
            ax.set_ylabel("ms per frame")
            ax.legend(fontsize=8)
        if g.get("frames"):
            fr = g["frames"]
            axes[2].loglog(
                fr["frames"], fr["seconds"], ".-", label=f"scan (slope {_slope_text(fr['slope'])})"
            )
            axes[2].legend(fontsize=8)
        axes[2].set_xlabel("frames after the first")
        axes[2].set_ylabel("s")
        fig.suptitle("Cost growth")
        _save(fig, out / "growth.png")
        plt.close(fig)
        written.append("growth.png")
    return written

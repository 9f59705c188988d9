"""The perf section: time against rms error from ``perf/perf.json`` (``laserbench perf``), with the
Cramér-Rao bound as a floor line when the file gives or implies one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.reporting import figures
from bench.reporting.document import Document, make_figure
from bench.reporting.results import ReportError, read_json

__all__ = ["perf_section"]


def perf_section(doc: Document, results_dir: Path) -> None:
    path = results_dir / "perf" / "perf.json"
    doc.heading(2, "Time against error (perf)")
    try:
        data = read_json(path)
    except (ReportError, OSError) as exc:
        doc.note(f"{exc}: Pareto plot left out.")
        return
    entries = data.get("extractors", []) if isinstance(data, dict) else []
    entries = [e for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []
    if not entries:
        doc.note(f"{path.relative_to(results_dir)} lists no extractors: Pareto plot left out.")
        return

    def label(e):
        return f"{e.get('name')} ({e['dtype']})" if e.get("dtype") else str(e.get("name"))

    series = {
        "normal columns": [(label(e), e.get("ms_per_frame"), e.get("rms_normal_px")) for e in entries],
        "saturated columns": [(label(e), e.get("ms_per_frame"), e.get("rms_saturated_px")) for e in entries],
    }
    floor = data.get("crlb_px") if isinstance(data.get("crlb_px"), int | float) else None
    if floor is None:
        # crlb_ratio = rms / CRLB, so each entry implies the bound; they share one frame set.
        implied = [
            e["rms_normal_px"] / e["crlb_ratio"]
            for e in entries
            if figures.positive(e.get("rms_normal_px")) and figures.positive(e.get("crlb_ratio"))
        ]
        floor = float(np.median(implied)) if implied else None
    if floor is None:
        doc.note("perf.json gives no Cramér-Rao bound (no crlb_px or crlb_ratio): no CRLB line.")
    doc.figure_row(
        [
            make_figure(
                "perf-pareto",
                "time against error (perf.json)",
                figures.pareto(
                    series,
                    floor=("CRLB", floor) if floor is not None else None,
                    title="Time against rms error, normal and saturated columns (perf.json)",
                ),
            )
        ]
    )

"""Step-edge artefact against the beam waist: height error at ``edge`` pixels of scan_target.

Run: ``.venv/bin/python tools/findings/measure_edge.py`` (a few minutes on 2 cores).
For each sheet waist (1/e² half-thickness w0) a short scan crosses scan_target's 20 mm step block
(both faces across the scan: the leading face's camera occlusion, the trailing face's laser
shadow) in 0.25 mm steps, each waist with its own auto exposure (a narrower sheet is brighter:
at the scene's fixed exposure 0.3 mm clips); the table gives the edge pixels the truth marks
(±1.5 w), how many of them read a height, and the error of those heights against the centre
plane's truth where it has one, with the error outside edge pixels for comparison. Writes
``results/findings/edge_artefact.md``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from bench import fileio
from bench.pipeline.jobs.scan import run_scan
from bench.render import scene

ROOT = Path(__file__).resolve().parents[2]
WAISTS_MM = (0.3, 0.6, 1.2, 2.4)
STEP_MM = 0.25


def scan_block(waist: float, tmp: Path) -> dict:
    """Scan the step block's columns through both faces; scores restricted to those columns."""
    module = tmp / f"scan_target_w{str(waist).replace('.', 'p')}.py"
    module.write_text(
        "from pathlib import Path\n"
        "from bench.render.scene import load_module\n"
        f"_BASE = load_module(Path({str(ROOT / 'scenes' / 'scan_target.py')!r}))\n"
        f"DEFAULTS = {{**_BASE.DEFAULTS, 'waist': {waist!r}}}\n"
        "def scene(**params):\n"
        "    d = _BASE.scene(**{**DEFAULTS, **params})\n"
        "    d['sensor']['auto_exposure'] = True\n"
        "    return d\n"
    )
    # The block spans y 25..-5 in its rest frame; the sheet sees rest-frame y = -shift, so shifts
    # -30..+10 cover both faces with their occlusion and shadow (160 frames).
    frames = int(40 / STEP_MM)
    r = run_scan(
        scene.resolve(module),
        frames=frames,
        step_mm=STEP_MM,
        start_mm=-30.0,
        extractor="gaussian",
        cache_root=tmp,
    )
    x = r.range_image.x_mm
    cols = (x > 8.0) & (x < 32.0)  # inside the block's 5..35 mm span, away from its sides
    edge = (r.states == 0)[:, cols]
    m, t = r.heights[:, cols], r.truth[:, cols]
    measured = edge & np.isfinite(m)
    both = measured & np.isfinite(t)
    err = np.abs(m - t)[both]
    other = ~edge & np.isfinite(m) & np.isfinite(t)
    return {
        "waist_mm": waist,
        "exposure_us": float(r.scores["exposure"]["exposure_time_us"]),
        "edge_frames_per_column": float(edge.sum() / cols.sum()),
        "edge_pixels": int(edge.sum()),
        "edge_measured_share": float(measured.sum() / max(edge.sum(), 1)),
        "edge_mean_abs_mm": float(err.mean()) if err.size else float("nan"),
        "edge_p95_abs_mm": float(np.percentile(err, 95)) if err.size else float("nan"),
        "edge_max_abs_mm": float(err.max()) if err.size else float("nan"),
        "outside_mean_abs_mm": float(np.abs(m - t)[other].mean()),
        "filled_outside_edges": int((~edge & np.isfinite(m) & np.isnan(t)).sum()),
    }


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        rows = [scan_block(w, Path(tmp)) for w in WAISTS_MM]
    header = list(rows[0])
    lines = [
        "# Step-edge artefact against the beam waist (scan_target, 20 mm step block)",
        "",
        "Measured by `tools/findings/measure_edge.py` (CPU llvm_ad_mono, 16 spp, gaussian extractor, "
        f"{STEP_MM} mm steps, block columns x 8..32 mm, auto exposure per waist). `edge` pixels: "
        "the truth's edge state (the sheet's "
        "±1.5 w straddles a depth discontinuity or an occluding contour). Errors against the centre "
        "plane's truth where it sees the surface.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---:" for _ in header) + " |",
    ]
    for r in rows:
        lines.append(
            "| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r.values()) + " |"
        )
    text = "\n".join(lines) + "\n"
    fileio.write_text(ROOT / "results" / "findings" / "edge_artefact.md", text)
    print(text)


if __name__ == "__main__":
    main()

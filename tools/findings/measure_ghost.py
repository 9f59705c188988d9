"""Ghost picks in ``ghost_corner``: how often each extractor/policy reports the ghost.

Run: ``.venv/bin/python tools/findings/measure_ghost.py`` (about 30 s on 2 cores).
A second peak: a local maximum of the noise-free laser radiance (smoothed over 3 rows) at least
``GHOST_MIN_PX`` rows from the true row with >= ``GHOST_MIN_REL`` of the column's direct-line peak.
A pick is "ghost" when it is > ``GHOST_MIN_PX`` px from the true (direct) row.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from bench.pipeline.frames.frame import render_frame
from bench.render import scene
from extractors import registry

GHOST_MIN_PX = 3.0
GHOST_MIN_REL = 0.3
EXTRACTORS = ("max", "cog", "gaussian", "parabola", "steger", "fir_peak", "blais_rioux", "robust")
POLICIES = ("brightest", "continuity", "first", "last")


def true_rows(truth, width: int) -> np.ndarray:
    """(W,) the (single) valid crossing per column, NaN elsewhere."""
    out = np.full(width, np.nan)
    v = truth.state == "valid"
    out[truth.cols[v]] = truth.rows[v]
    return out


def ghost_columns(laser: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(W,) bool: a second radiance peak >= GHOST_MIN_PX rows from the true row."""
    sm = uniform_filter1d(laser.astype(np.float64), 3, axis=0)
    r = np.arange(sm.shape[0])[:, None]
    near = np.abs(r - rows[None, :]) <= 2
    direct = np.where(near, sm, 0).max(0)
    far = np.where(np.abs(r - rows[None, :]) > GHOST_MIN_PX, sm, 0)
    is_max = np.zeros_like(sm, dtype=bool)
    is_max[1:-1] = (sm[1:-1] >= sm[:-2]) & (sm[1:-1] >= sm[2:])
    return np.isfinite(rows) & ((far * is_max).max(0) >= GHOST_MIN_REL * direct)


def main() -> None:
    frame = render_frame(scene.resolve("ghost_corner"))
    rows = true_rows(frame.truth, frame.frame.shape[1])
    groove = np.isfinite(rows) & (np.abs(rows - 320.0) > 0.5)  # columns on the flanks
    ghost = ghost_columns(frame.laser, rows)
    print(f"groove columns {groove.sum()}, with a second peak {int((ghost & groove).sum())}")
    for ex in EXTRACTORS:
        line = []
        for pol in POLICIES:
            res = registry.load(ex).extract(
                frame.frame, saturation_level=frame.meta["full_scale"], policy=pol
            )
            picked = np.asarray(res.rows, dtype=np.float64)
            rep = groove & np.isfinite(picked)
            wrong = rep & (np.abs(picked - rows) > GHOST_MIN_PX)
            ok = rep & ~wrong
            err = np.abs(picked - rows)[ok]
            line.append(f"{pol}: ghost {wrong.sum() / groove.sum():5.1%} |e| {err.mean():.2f}px")
        print(f"{ex:11s} " + "  ".join(line))


if __name__ == "__main__":
    main()

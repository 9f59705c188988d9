"""Extractor speed on a realistic 640 x 480 uint8 frame, relative to one memory pass.

``laserbench perf extractors`` prints the table. The reference pass is ``frame.sum(axis=0)``
measured in the same run, so ratios are comparable across machines.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from bench.model import line_frames
from bench.timing import median_ms, paired_samples
from extractors import registry

#: Frame geometry of the speed test (the frame itself: ``bench.model.line_frames.speed_frame``).
HEIGHT, WIDTH = line_frames.SPEED_HEIGHT, line_frames.SPEED_WIDTH
#: Targets (x the memory pass): the speed issue's, at 640x480 8-bit and 2048x1088 12-bit alike
#: (the design brief asked for cog <= 2, gaussian <= 4, steger <= 40).
TARGETS = {"cog": 1.5, "gaussian": 2.0, "steger": 8.0, "robust": 10.0}
synthetic_frame = line_frames.speed_frame


def measure(names: Iterable[str] | None = None, repeats: int = 50) -> list[dict]:
    """Median time per frame of each extractor and its ratio to one memory pass.

    Parameters
    ----------
    names : iterable of str, optional
        Extractors to time (default: all installed).
    repeats : int
        Timed calls per extractor (after one warm-up call).

    Returns
    -------
    list of dict
        ``name``, ``ms`` (median ms per frame), ``ratio`` (ms / memory-pass ms), ``target``
        (ratio target or None), ``pass_ms`` (memory pass, ms), ``valid_columns`` (non-NaN rows).
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    frame = synthetic_frame()
    names = list(names) if names is not None else list(registry.available())
    frame.sum(axis=0)
    out = []
    for name in names:
        ext = registry.load(name)
        res = ext.extract(frame)  # warm-up (imports, caches)
        # The memory pass timed in turn with the extractor (bench.timing.paired_samples).
        calls, passes = paired_samples(lambda ext=ext: ext.extract(frame), lambda: frame.sum(axis=0), repeats)
        ms, pass_ms = median_ms(calls), median_ms(passes)
        out.append(
            {
                "name": name,
                "ms": ms,
                "ratio": ms / pass_ms,
                "target": TARGETS.get(name),
                "pass_ms": pass_ms,
                "valid_columns": int(np.isfinite(res.rows).sum()),
            }
        )
    return out


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`measure` output."""
    if rows:  # each extractor's own pass, timed in turn with it: their median here
        passes = sorted(r["pass_ms"] for r in rows)
        lines = [
            f"memory pass frame.sum(axis=0): {passes[len(passes) // 2]:.3f} ms (timed beside each extractor)"
        ]
    else:
        lines = ["no extractors"]
    lines.append(f"{'extractor':<16}{'ms/frame':>10}{'x pass':>9}{'target':>9}{'valid cols':>12}")
    for r in rows:
        target = f"<={r['target']:g}" if r["target"] else "-"
        lines.append(f"{r['name']:<16}{r['ms']:>10.3f}{r['ratio']:>9.2f}{target:>9}{r['valid_columns']:>12}")
    return "\n".join(lines)

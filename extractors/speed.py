"""Extractor speed on a realistic 640 x 480 uint8 frame, relative to one memory pass.

``python -m extractors.speed`` prints the table. The reference pass is ``frame.sum(axis=0)``
measured in the same run, so ratios are comparable across machines.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import numpy as np

from extractors import registry

#: Frame geometry and line model of the speed test.
HEIGHT, WIDTH = 480, 640
LINE_SIGMA = 2.0  # px
LINE_PEAK = 220.0  # counts
BACKGROUND = 30.0  # counts
NOISE_SIGMA = 3.0  # counts
#: Targets (x the memory pass) from the design brief.
TARGETS = {"cog": 2.0, "gaussian": 4.0, "steger": 40.0}


def synthetic_frame(seed: int = 0) -> np.ndarray:
    """(480, 640) uint8: a gently curved Gaussian line (sigma 2 px, peak 220) on 30 counts + noise."""
    rng = np.random.default_rng(seed)
    cols = np.arange(WIDTH)
    centre = HEIGHT / 2 + 40.0 * np.sin(cols / 90.0) + 0.37
    r = np.arange(HEIGHT)[:, None]
    line = (LINE_PEAK - BACKGROUND) * np.exp(-0.5 * ((r - centre[None, :]) / LINE_SIGMA) ** 2)
    frame = BACKGROUND + line + rng.normal(0.0, NOISE_SIGMA, (HEIGHT, WIDTH))
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8)


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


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
    pass_ms = _median_ms(lambda: frame.sum(axis=0), max(repeats, 200))
    out = []
    for name in names:
        ext = registry.load(name)
        res = ext.extract(frame)  # warm-up (imports, caches)
        ms = _median_ms(lambda ext=ext: ext.extract(frame), repeats)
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
    lines = [f"memory pass frame.sum(axis=0): {rows[0]['pass_ms']:.3f} ms" if rows else "no extractors"]
    lines.append(f"{'extractor':<16}{'ms/frame':>10}{'x pass':>9}{'target':>9}{'valid cols':>12}")
    for r in rows:
        target = f"<={r['target']:g}" if r["target"] else "-"
        lines.append(f"{r['name']:<16}{r['ms']:>10.3f}{r['ratio']:>9.2f}{target:>9}{r['valid_columns']:>12}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_table(measure()))

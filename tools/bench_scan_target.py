"""Benchmark: a scan_target scan with ground truth from an empty cache, against the naive path.

    .venv/bin/python tools/bench_scan_target.py [--frames 200] [--naive-frames N]

One process, one run of each, both from an empty render cache:

* the bench's scan (``run_scan``): laser band only, direct light where the probe says so, truth
  over the band, frame cache written;
* the naive path (``run_scan(full_frame=True)``): every frame rendered in full at the scene's
  spp, no band, no cache.

Prints wall and CPU seconds of each, their ratio, and the errors (mean |error|, coverage, edge
pixels, cloud-to-mesh mean) so that "equal error" can be checked in the same run. With
``--naive-frames`` smaller than ``--frames`` the naive time is extrapolated per frame (said so
in the output). Also times ``laserbench design`` on a 40 x 40 x 20 mm box (target <= 5 s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--naive-frames", type=int, default=None)
    # A peak threshold (counts above background): without it the gaussian extractor reads the
    # ambient light in laser shadows as lines, and the band path (which searches only the band)
    # keeps more of those readings than the full-column search, whose spurious maxima mostly fall
    # out of range; with it both paths' mean |error| agree to < 1 % (60-frame check: 0.1052 vs 0.1050).
    parser.add_argument("--threshold", type=float, default=20.0)
    args = parser.parse_args()
    naive_frames = args.naive_frames or args.frames

    from bench.pipeline.jobs.scan import run_scan
    from bench.render import scene

    source = scene.resolve("scan_target")
    rows = []
    for label, frames, full in (("bench scan", args.frames, False), ("naive full frame", naive_frames, True)):
        with tempfile.TemporaryDirectory() as cache:
            result, wall, cpu = _timed(
                lambda frames=frames, full=full, cache=cache: run_scan(
                    source,
                    frames=frames,
                    step_mm=None,
                    extractor="gaussian",
                    threshold=args.threshold,
                    cache_root=Path(cache),
                    full_frame=full,
                )
            )
        s = result.scores
        rows.append((label, frames, wall, cpu, s))
        t = result.timings
        print(
            f"{label}: {frames} frames, wall {wall:.1f} s, cpu {cpu:.1f} s "
            f"(render {t['render_s']:.1f}, truth {t['truth_s']:.1f}, "
            f"cloud-to-mesh {t['cloud_to_mesh_s']:.1f}); "
            f"mean |err| {s['mean_abs_mm']:.4f} mm, coverage {s['coverage']:.4f}, "
            f"edge px {s['edge_pixels']}, filled {s['filled_holes']}, false {s['false_holes']}, "
            f"cloud-to-mesh mean {s['cloud_to_mesh_mm']['mean']:.4f} mm",
            flush=True,
        )
    (_, f0, w0, c0, _), (_, f1, w1, c1, _) = rows
    scale = f0 / f1
    note = "" if f0 == f1 else f" (naive extrapolated from {f1} frames)"
    print(f"speed-up at {f0} frames: wall {w1 * scale / w0:.2f}x, cpu {c1 * scale / c0:.2f}x{note}")

    with tempfile.TemporaryDirectory() as tmp:
        part = Path(tmp) / "part.stl"
        code = (
            "import trimesh; b = trimesh.creation.box(extents=(40, 40, 20)); "
            f"b.apply_translation((0, 0, 10)); b.export(r'{part}')"
        )
        subprocess.run([sys.executable, "-c", code], check=True)
        exe = Path(sys.executable).parent / "laserbench"
        t = time.perf_counter()
        subprocess.run(
            [str(exe), "design", str(Path(tmp) / "d"), "--part", str(part)], check=True, capture_output=True
        )
        print(f"laserbench design: {time.perf_counter() - t:.2f} s wall (process start included)")


if __name__ == "__main__":
    main()

"""Writing a finished scan: every output staged beside the folder, then moved in together
(``docs/formats.md`` lists each file and its fields)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bench import fileio
from bench.metrics import point_cloud
from bench.metrics.rangeimage import RangeImage
from bench.provenance import versions

if TYPE_CHECKING:
    from bench.pipeline.jobs.scan import ScanResult


def write_scan(
    result: ScanResult,
    out_dir: Path,
    *,
    source,
    extractor: str,
    step_mm: float,
    overrides: dict | None = None,
    calibration: str | None = None,
) -> None:
    """Write every scan output into ``out_dir``: all are written into a staging folder first and
    then moved in, so a failure while writing leaves the previous scan's files untouched;
    ``overrides`` (``--set``) are recorded in ``range.json`` and ``scan_scores.json``."""
    from bench.render import scene

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    extra = {
        "frames": int(result.heights.shape[0]),
        "step_mm": step_mm,
        "extractor": extractor,
        "scene": source.name,
        "scene_hash": scene.scene_hash(source, inputs=result.scores.get("scene_inputs")),
        "invalid": "raw 0 (height = raw * resolution_z + offset_z for raw > 0)",
    }
    if overrides:
        extra["overrides"] = dict(overrides)
    extra["calibration"] = calibration or "the scene's true map (ray-cast homography)"
    staging = Path(tempfile.mkdtemp(dir=out_dir, prefix=".scan-staging-"))
    try:
        fileio.write_json(
            staging / "scan_scores.json",
            {**result.scores, **extra, "timings": result.timings, "versions": versions()},
        )
        # The rectified grid (metric x, y in the world frame) is the range image; the per-column
        # grid the sensor saw is kept as range_native.*.
        truth = result.truth if result.truth_rectified is None else result.truth_rectified
        RangeImage.heights_to_exr(staging / "truth_range.exr", truth.astype(np.float32))
        result.range_image.write_exr(staging / "range.exr")
        if result.sigma_rectified is not None:
            # The predicted 1-sigma height uncertainty of the point each cell holds, mm (NaN:
            # no point, or a point the model does not hold for: scan_scores.json "uncertainty").
            RangeImage.heights_to_exr(staging / "range_sigma.exr", result.sigma_rectified.astype(np.float32))
        result.range_image.write_png(staging / "range.png", staging / "range.json", extra=extra)
        fileio.write_tiff_float(staging / "range.tif", result.range_image.heights_mm.astype(np.float32))
        if result.native is not None:
            RangeImage.heights_to_exr(staging / "truth_range_native.exr", result.truth.astype(np.float32))
            result.native.write_exr(staging / "range_native.exr")
            result.native.write_png(staging / "range_native.png", staging / "range_native.json", extra=extra)
        if result.states is not None:
            fileio.write_png(staging / "truth_states.png", result.states.astype(np.uint8))
        if result.points is not None:
            point_cloud.write_ply(staging / "cloud.ply", result.points)
            point_cloud.write_csv(staging / "cloud.csv", result.points)
        else:
            result.range_image.write_ply(staging / "cloud.ply", invalid="drop")
        for name in sorted(os.listdir(staging)):
            os.replace(staging / name, out_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)

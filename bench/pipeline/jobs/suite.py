"""The main job: every extractor on every scene of the suite, scored per segment.

For each scene: render (or reuse) a frame, run each extractor through the crash-isolating
:class:`bench.pipeline.isolation.runner.ExtractorRunner`, score the rows against the ground truth and write
``OUT/<scene>/scores.csv``, ``scores.json`` and ``scores.md`` next to the frame's own files.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from bench import fileio, markdown
from bench.metrics import derived, score
from bench.pipeline.frames.frame import Frame

# machine, git_commit are also imported from here by older callers (re-exported).
from bench.provenance import git_commit, machine, versions

#: Scenes of the default suite (names under scenes/).
DEFAULT_SUITE = (
    "profile_target",
    "textbook_profile",
    "profile_target_untilted",
    "calibration_steps",
    "electrode_burr",
    "ghost_corner",
    "translucent_block",
)
#: Timed repetitions per extractor and frame (median reported); the first call also warms caches.
TIMING_REPEATS = 5


def extract_and_time(runner, name: str, frame: Frame, repeats: int = TIMING_REPEATS, roi=None):
    """Run one extractor on a frame ``repeats`` times; returns (first outcome, median ms).

    ``roi``: (row_min, row_max) half-open search rows passed to the extractor (None: all rows).
    """
    from bench.timing import median_ms, sample_seconds

    level = frame.meta.get("full_scale")

    def run():
        return runner.run(name, frame.frame, saturation_level=level, roi=roi)

    outcome = run()
    times = [outcome.seconds]
    if outcome.status == "ok":
        # The worker's own clock (outcome.seconds): the frame's trip to the worker is not timed.
        times += sample_seconds(run, repeats - 1, seconds=lambda o: o.seconds, ok=lambda o: o.status == "ok")
    return outcome, median_ms(times)


def score_frame(
    frame: Frame,
    names: Sequence[str],
    runner,
    scene_name: str,
    log_dir: Path | None = None,
    *,
    frame_key: str | None = None,
    cache_root: Path | None = None,
    gross_px: float = score.GROSS_ERROR_PX,
    lines: dict | None = None,
    lines_out: dict | None = None,
    calibration=None,
):
    """Per-segment score rows of every extractor on one frame; returns (rows, outcomes by name).

    ``calibration``: the image -> laser-plane map the mm scores measure with (a fitted one from
    ``laserbench calibrate``); None: the frame's own (true) map. The truth is the ray caster's either way.

    ``lines``, when given, receives each extractor's ``LineResult`` by name (None when it did not
    finish; a memoised result stored without peak/width comes back with those NaN); ``lines_out``
    each extractor's (W,) extracted rows (None unless ok), for :func:`comparisons`; ``gross_px`` is
    the gross-error threshold of the scores (px).

    ``runner`` may be a callable returning the runner, so it is only built when something runs.
    With ``frame_key`` and ``cache_root``, unchanged extractors reuse their memoised rows
    (``bench.pipeline.isolation.result_cache``). A failing plugin's log goes to ``log_dir/<name>.log``
    (the name made a safe file name, ``bench.fileio.safe_filename``).
    """
    from bench.pipeline.isolation import result_cache as results_cache

    rows, outcomes = [], {}
    for name in names:
        key = results_cache.result_key(frame_key, name) if cache_root is not None else None
        hit = results_cache.load(cache_root, key) if key else None
        if hit is not None:
            status, line, ms = hit
            outcomes[name] = {
                "status": status,
                "message": "memoised result",
                "memoised": True,
                "result_cache": "hit",
            }
            if lines is not None:
                from extractors.base import LineResult

                lines[name] = results_cache.load_line(cache_root, key) or LineResult.from_rows(line)
        else:
            active = runner() if callable(runner) else runner
            outcome, ms = extract_and_time(active, name, frame)
            status = outcome.status
            line = outcome.result.rows if status == "ok" else None
            outcomes[name] = {
                "status": status,
                "message": outcome.message,
                "memoised": False,
                "result_cache": "miss",
            }
            if lines is not None:
                lines[name] = outcome.result if status == "ok" else None
            if key:
                results_cache.store(cache_root, key, status, line, ms, result=outcome.result)
            if log_dir is not None and status != "ok" and outcome.log:
                # The name is the plugin's own choice: never a path (``../x``, ``a/b``).
                fileio.write_text(log_dir / f"{fileio.safe_filename(name)}.log", outcome.log)
        rows += score.score_line(
            frame.truth,
            line,
            frame.calibration if calibration is None else calibration,
            scene=scene_name,
            extractor=name,
            status=status,
            ms_per_frame=ms,
            gross_px=gross_px,
        )
        if lines_out is not None:
            lines_out[name] = line if status == "ok" else None
    return rows, outcomes


def comparisons(frame: Frame, lines: dict) -> list[dict]:
    """Paired bootstrap comparisons of mean |error| per segment (:mod:`bench.metrics.robust_stats`)
    between the extractors that returned a line on the frame."""
    from bench.metrics import robust_stats

    masks = frame.truth.segment_masks()
    errors = {}
    for name, line in lines.items():
        if line is None:
            continue
        err, _ = derived.signed_errors(frame.truth, line, frame.calibration)
        errors[name] = {seg: np.where(masks[seg], err, np.nan) for seg in robust_stats.COMPARED_SEGMENTS}
    return robust_stats.compare_extractors(errors)


def calibration_record(calibration=None, file: str | None = None) -> dict:
    """What ``scores.json`` ``"calibration"`` says about the map the mm figures used:
    ``{"source": "scene", "file": None}`` (the scene's true map) or ``{"source": "file", "file": path,
    "type": class name}`` (``--calibration``)."""
    if calibration is None:
        return {"source": "scene", "file": None}
    return {"source": "file", "file": file, "type": type(calibration).__name__}


#: What differs from run to run with the same results: the timings, where the run happened, and
#: whether a result came from the cache. scores.csv and scores.md that would differ only in these
#: are not rewritten, so a tracked table changes only when a result changes (``./run.sh demo``
#: leaves git clean); scores.json and meta.json, which say what this run did (cache hit or miss,
#: timings), are written every run and are not tracked in results/.
VOLATILE_ROW_KEYS = ("ms_per_frame",)


def _same_scores(out_dir: Path, rows: list[dict]) -> bool:
    """Whether ``out_dir``'s scores.csv (and scores.md beside it) hold these results already,
    the volatile columns (:data:`VOLATILE_ROW_KEYS`) aside, cell for cell as written."""
    import csv
    import io

    old_csv, md = out_dir / "scores.csv", out_dir / "scores.md"
    if not (old_csv.is_file() and md.is_file()):
        return False

    def table(text: str) -> list[list[str]]:
        lines = list(csv.reader(io.StringIO(text)))
        if not lines:
            return []
        keep = [i for i, name in enumerate(lines[0]) if name not in VOLATILE_ROW_KEYS]
        return [[line[i] for i in keep if i < len(line)] for line in lines]

    try:
        return table(old_csv.read_text()) == table(score.scores_text(rows))
    except (OSError, ValueError):
        return False


def write_scene_scores(
    out_dir: Path,
    rows: list[dict],
    frame: Frame,
    outcomes: dict | None = None,
    comparisons: list[dict] | None = None,
    gross_px: float = score.GROSS_ERROR_PX,
    calibration: dict | None = None,
) -> None:
    """``scores.csv``, ``scores.json`` (with provenance, the gross-error threshold, the paired
    ``comparisons`` and the ``calibration`` the mm figures used) and ``scores.md`` for one scene.

    ``calibration``: the record of :func:`calibration_record`; None: the scene's true map.
    """
    from bench.metrics.robust_stats import best_not_significant

    comparisons = comparisons or []
    document = {
        "scene": frame.meta.get("scene"),
        "scene_hash": frame.meta.get("scene_hash"),
        "seed": frame.meta.get("seed"),
        "spp": frame.meta.get("spp"),
        "variant": frame.meta.get("variant"),
        "machine": machine(),
        "commit": git_commit(),
        "versions": versions(),
        "outcomes": outcomes or {},
        "gross_error_px": gross_px,
        "rows": rows,
        "comparisons": comparisons,
        "calibration": calibration or {"source": "scene", "file": None},
    }
    same = _same_scores(out_dir, rows)
    fileio.write_json(out_dir / "scores.json", document)  # this run's cache states and provenance
    if same:
        return  # the same results: the tables (and the timings in them) stay as they are
    score.write_scores(out_dir / "scores.csv", rows)
    ties = best_not_significant(rows, comparisons)
    fileio.write_text(
        out_dir / "scores.md",
        f"# {markdown.literal(frame.meta.get('scene'))}\n\n"
        + score.scores_markdown(rows, gross_px=gross_px, ties=ties)
        + "\n",
    )


def run_suite(
    scenes: Sequence,
    names: Sequence[str],
    out: Path,
    *,
    get_frame: Callable,
    progress: Callable[[str], None] | None = None,
    cache_root: Path | None = None,
    gross_px: float = score.GROSS_ERROR_PX,
    runner_options: dict | None = None,
    outcomes_by_scene: dict | None = None,
    calibration=None,
    calibration_file: str | None = None,
) -> dict[str, list[dict]]:
    """Run the main job; returns score rows per scene name.

    ``get_frame(source) -> (Frame, cache key or None)`` renders or reuses a frame (the CLI wires
    the render cache in); with ``cache_root`` extractor results are memoised too.
    ``runner_options`` go to :class:`ExtractorRunner` (``timeout_s``, ``memory_mb``);
    ``outcomes_by_scene``, when given, receives each scene's outcomes (status and reason by name).
    Besides the scores, every scene gets ``rows.csv`` (``bench.metrics.rows``).
    ``calibration`` (loaded from ``calibration_file``): measure heights, ``x_mm`` and the mm scores
    through it instead of each scene's true map (``--calibration``); checked against each frame's size.
    """
    from bench.pipeline.frames.frame import write_frame
    from bench.pipeline.isolation.runner import ExtractorRunner

    results = {}
    runner = None

    def get_runner():
        nonlocal runner
        if runner is None:
            runner = ExtractorRunner(list(names), **(runner_options or {}))
        return runner

    try:
        for source in scenes:
            if progress:
                progress(f"{source.name}: frame")
            frame, key = get_frame(source)
            scene_dir = out / source.name
            if calibration is not None:
                from bench.model.user_calibration import check_width

                h, w = frame.frame.shape[:2]
                check_width(calibration, w, h, where=f"--calibration {calibration_file}")
            write_frame(frame, scene_dir, key=key)
            if progress:
                progress(f"{source.name}: extracting")
            lines: dict = {}
            line_rows: dict = {}
            rows, outcomes = score_frame(
                frame,
                names,
                get_runner,
                source.name,
                log_dir=scene_dir,
                frame_key=key,
                cache_root=cache_root,
                gross_px=gross_px,
                lines=lines,
                lines_out=line_rows,
                calibration=calibration,
            )
            if progress:
                progress(f"{source.name}: paired comparisons")
            record = calibration_record(calibration, calibration_file)
            write_scene_scores(
                scene_dir, rows, frame, outcomes, comparisons(frame, line_rows), gross_px, record
            )
            from bench.metrics.rows import write_rows

            write_rows(
                scene_dir / "rows.csv", lines, frame.calibration if calibration is None else calibration
            )
            if outcomes_by_scene is not None:
                outcomes_by_scene[source.name] = outcomes
            results[source.name] = rows
    finally:
        if runner is not None:
            runner.close()
    return results

"""``laserbench`` command line (typer + rich).

User mistakes end as one line on stderr (``laserbench: error: ...``) and exit code 2; nothing is
left half-written because every file is written to a temporary name and renamed. Progress goes
to stderr and only on a terminal outside CI. Mitsuba is imported only by commands that render.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Physically based test bench for laser-line (sheet-of-light) extraction.",
    pretty_exceptions_enable=False,
)


def _register_groups() -> None:
    import bench.cli.sweep  # noqa: F401  (registers `laserbench sweep` on this app)
    from bench.cli.perf import perf_app
    from bench.cli.regression import regression_app

    app.add_typer(perf_app, name="perf")
    app.add_typer(regression_app, name="regression")


class UserError(Exception):
    """A mistake in the user's input: printed as one line, exit code 2."""


_failed: list[str] = []  # messages already printed (main must not print an interrupt twice)


def _fail(message: str, code: int = 2):
    typer.echo(f"laserbench: error: {message}", err=True)
    _failed.append(message)
    raise typer.Exit(code)


def _interactive() -> bool:
    return sys.stderr.isatty() and not os.environ.get("CI")


class Progress:
    """A rich status line on stderr when interactive; silent otherwise."""

    def __init__(self):
        self._status = None
        if _interactive():
            from rich.console import Console

            self._status = Console(stderr=True).status("starting")

    def __enter__(self):
        if self._status:
            self._status.__enter__()
        return self

    def __exit__(self, *exc):
        if self._status:
            self._status.__exit__(*exc)

    def __call__(self, message: str):
        if self._status:
            self._status.update(message)


def _output_dir(path: Path) -> Path:
    """Create ``path`` and check it is writable (one-line error otherwise)."""
    from bench import fileio

    try:
        return fileio.writable_dir(path)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _guard(func):
    """Turn the bench's user-facing exceptions into one-line errors."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from bench.render.mitsuba_env import BackendError
        from bench.render.scene import SceneError
        from extractors.base import ExtractorInputError
        from extractors.registry import UnknownExtractorError

        try:
            return func(*args, **kwargs)
        except (UserError, SceneError, BackendError, UnknownExtractorError, ExtractorInputError) as exc:
            if os.environ.get("LASERBENCH_DEBUG"):  # e.g. the traceback inside a user's scene
                import traceback

                traceback.print_exception(exc, file=sys.stderr)
            _fail(str(exc))
        except KeyboardInterrupt:
            _fail("interrupted; outputs written so far are complete files", code=130)
        except (typer.Exit, typer.Abort):
            raise
        except Exception as exc:  # a bench bug: one line for the user, the traceback on request
            if _interrupted(exc):  # Ctrl-C inside an extension's import (Mitsuba) arrives wrapped
                _fail("interrupted; outputs written so far are complete files", code=130)
            environment = _environment_error(exc)
            if environment:
                _fail(environment)
            if os.environ.get("LASERBENCH_DEBUG"):
                raise
            from bench.errors import one_line

            _fail(
                f"internal error: {type(exc).__name__}: {one_line(str(exc))} "
                "(LASERBENCH_DEBUG=1 shows the traceback)",
                code=1,
            )

    return wrapper


#: ``--set KEY=VALUE`` (repeatable), shared by render, run, scan and experiment.
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a scene parameter (its <default> / DEFAULTS), typed from the default; repeatable.",
    ),
]
#: Defaults of the isolation limits (also ExtractorRunner's): seconds per call, MiB per call.
DEFAULT_TIMEOUT_S = 30.0
DEFAULT_MEMORY_MB = 2048


def _extractor_names(extractors: str | None, exclude: str | None = None) -> list[str]:
    """The extractor list of a command: the named specs (default: all installed) minus --exclude."""
    from extractors import registry

    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    if exclude:
        dropped = set(registry.split_specs(exclude))
        unknown = dropped - set(names)
        if unknown:
            raise UserError(
                f"--exclude {', '.join(sorted(unknown))}: not in the extractor list {', '.join(names)}"
            )
        names = [n for n in names if n not in dropped]
        if not names:
            raise UserError("--exclude leaves no extractor to run")
    return names


def _runner_options(timeout: float, memory_limit: float | None) -> dict:
    if not timeout > 0:
        raise UserError(f"--timeout must be > 0 s, got {timeout}")
    if memory_limit is not None and not memory_limit > 0:
        raise UserError(f"--memory-limit must be > 0 MB, got {memory_limit}")
    return {"timeout_s": float(timeout), "memory_mb": memory_limit}


def _interrupted(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is anywhere in the exception's cause/context chain."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


#: errno values that mean the machine or the user's folders, not the bench: a full disk, a
#: read-only or foreign folder, a folder where a file should go.
_ENVIRONMENT_ERRNOS = (
    "ENOSPC",
    "EDQUOT",
    "EROFS",
    "EACCES",
    "EPERM",
    "EISDIR",
    "ENOTDIR",
    "EFBIG",
    "ENAMETOOLONG",
)


def _environment_error(exc: BaseException) -> str:
    """One line for an OSError caused by the environment (exit 2), "" for anything else."""
    import errno

    if not isinstance(exc, OSError) or exc.errno is None:
        return ""
    if errno.errorcode.get(exc.errno) not in _ENVIRONMENT_ERRNOS:
        return ""
    # A rename names its temporary file first and the target second: the user wants the target.
    target = exc.filename2 or exc.filename
    where = f"{target}: " if target else ""
    return f"cannot write {where}{exc.strerror or exc}"


def _positive(name: str, value: int | None):
    if value is not None and value <= 0:
        raise UserError(f"{name} must be > 0, got {value}")


@app.command()
@_guard
def render(
    scene: Annotated[str, typer.Argument(help="Scene file (.xml/.py) or a name under scenes/.")],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/render"),
    seed: Annotated[int | None, typer.Option(help="Seed (Monte Carlo and sensor noise).")] = None,
    spp: Annotated[int | None, typer.Option(help="Samples per pixel (default: the scene's).")] = None,
    variant: Annotated[
        str | None, typer.Option(help="Mitsuba variant (default: env LASERBENCH_VARIANT, GPU, llvm_ad_mono).")
    ] = None,
    cache: Annotated[Path | None, typer.Option(help="Render cache folder (env LASERBENCH_CACHE).")] = None,
    set_: SetOption = None,
):
    """Render one frame: frame.png, radiance.exr, truth.csv, calibration.json, meta.json."""
    from bench.pipeline.frames import cached_frames, render_cache
    from bench.pipeline.frames.frame import write_frame
    from bench.render import scene as scenes

    _positive("--spp", spp)
    if seed is not None and seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    source = scenes.resolve(scene)
    overrides = scenes.parse_overrides(source, set_)
    out = _output_dir(out)
    with Progress() as progress:
        progress(f"loading {source.name}")
        frame, _, _ = cached_frames.scene_frame(
            source,
            root=render_cache.cache_dir(cache),
            spp=spp,
            seed=seed,
            variant=variant,
            progress=progress,
            params=overrides,
        )
        progress("writing")
        write_frame(frame, out)
    t = frame.meta.get("timings_s", {})
    typer.echo(
        f"{source.name}: wrote {out} (render {t.get('render', float('nan')):.2f} s, "
        f"truth {t.get('truth', float('nan')) * 1e3:.0f} ms)",
        err=True,
    )


@app.command("extractors")
@_guard
def list_extractors(
    params: Annotated[
        bool, typer.Option("--params", help="Also list every parameter: default, type and meaning.")
    ] = False,
):
    """List installed extractors: name, how they run (in-process or isolated), description, reference.

    Built-ins run in the bench's process; third-party plugins and ad-hoc ``file.py:function``
    extractors run isolated in a worker process (timeout, memory limit, crash containment).
    """
    import warnings

    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from extractors import registry

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = registry.describe_all()
    for w in caught:
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    # Piped output: no box characters, so each row starts with the extractor's name (grep, cut).
    box = Table().box if sys.stdout.isatty() else None
    table = Table("name", "kind", "runs", "description", "reference", show_lines=False, box=box)
    for r in rows:
        kind = "built-in" if r["builtin"] else "plugin"
        runs = "in-process" if r["builtin"] else "isolated"
        desc = r["description"] if not r["error"] else f"BROKEN: {r['error']}"
        table.add_row(escape(r["name"]), kind, runs, escape(desc), escape(r["reference"]))
    console = Console(width=200 if not sys.stdout.isatty() else None)
    console.print(table)
    if params:
        ptable = Table("extractor", "parameter", "default", "type", "meaning", show_lines=False)
        for r in rows:
            for p in r["parameters"]:
                ptable.add_row(escape(r["name"]), p["name"], repr(p["default"]), p["type"], escape(p["doc"]))
        console.print(ptable)
        console.print(
            "Set parameters in any extractor list: --extractors 'cog[half_width=3],gaussian[floor=0.01]'",
            markup=False,
        )


@app.command()
@_guard
def run(
    scenes_: Annotated[
        list[str] | None, typer.Argument(metavar="[SCENE]...", help="Scenes (default: the suite).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("results"),
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractor names (default: all).")
    ] = None,
    variant: Annotated[str | None, typer.Option(help="Mitsuba variant.")] = None,
    cache: Annotated[Path | None, typer.Option(help="Render cache folder (env LASERBENCH_CACHE).")] = None,
    report: Annotated[bool, typer.Option(help="Write OUT/report.html and OUT/report.md at the end.")] = True,
    gross_px: Annotated[
        float, typer.Option(help="Gross-error threshold: |err| above it counts in gross_errors, px.")
    ] = 1.0,
    seed: Annotated[
        int | None, typer.Option(help="Render seed of every scene (default: the scene's).")
    ] = None,
    set_: SetOption = None,
    exclude: Annotated[
        str | None, typer.Option(help="Comma-separated extractors to leave out of the list.")
    ] = None,
    timeout: Annotated[
        float, typer.Option(help="Seconds an isolated extractor may take per frame before it is stopped.")
    ] = DEFAULT_TIMEOUT_S,
    memory_limit: Annotated[
        float | None,
        typer.Option(help="MiB of address space an isolated extractor call may add (default 2048)."),
    ] = DEFAULT_MEMORY_MB,
):
    """The main job: render each scene, run every extractor, score, write tables, print a summary.

    Extractors: names or specs, ``cog[half_width=3]`` (parameters; its own row) or
    ``path/to/file.py:function`` (an ad-hoc plain function, run isolated).
    """
    from bench.pipeline.jobs.suite import DEFAULT_SUITE, run_suite
    from bench.render import scene as scenes
    from extractors import accelerator_notice

    if accelerator_notice():
        typer.echo(f"laserbench: note: {accelerator_notice()}", err=True)
    if not gross_px > 0 or gross_px == float("inf"):
        raise UserError(f"--gross-px must be a finite number > 0 px, got {gross_px}")

    if seed is not None and seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    sources = [scenes.resolve(s) for s in (scenes_ or DEFAULT_SUITE)]
    overrides = {s.name: scenes.parse_overrides(s, set_) for s in sources}
    names = _extractor_names(extractors, exclude)
    options = _runner_options(timeout, memory_limit)
    out = _output_dir(out)
    get_frame = _frame_getter(variant, cache, seed=seed, overrides=overrides)
    from bench.pipeline.frames import render_cache

    outcomes: dict = {}
    with Progress() as progress:
        results = run_suite(
            sources,
            names,
            out,
            get_frame=get_frame,
            progress=progress,
            cache_root=render_cache.cache_dir(cache),
            gross_px=gross_px,
            runner_options=options,
            outcomes_by_scene=outcomes,
        )
    _print_summary(results, gross_px)
    _print_reasons(outcomes)
    for scene_name, rows in results.items():
        if rows and all(not r.get("n") for r in rows):
            typer.echo(
                f"laserbench: warning: {scene_name}: no laser line in view (the ground truth has no "
                "valid crossing), so every score is empty",
                err=True,
            )
    if all(r["status"] != "ok" for rows in results.values() for r in rows):
        _fail("no extractor produced a result", code=1)
    if report:
        _write_report_if_changed(out)


@app.command()
@_guard
def extract(
    images: Annotated[
        list[str],
        typer.Argument(
            metavar="IMAGE...",
            help="Image files (PNG, TIFF, EXR, NPY), folders or glob patterns; several frames are a scan.",
        ),
    ],
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractors or specs (default: all installed).")
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(help="calibration.json of the bench, a 3x3 homography or a polynomial (see README)."),
    ] = None,
    truth: Annotated[
        Path | None, typer.Option(help="truth.csv (col,row,height_mm,state,saturated): scores as `run`.")
    ] = None,
    roi: Annotated[str | None, typer.Option(help="Search rows R0:R1 (half-open, image rows).")] = None,
    step: Annotated[float, typer.Option(help="Scan step between frames, mm (range image y).")] = 1.0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/extract"),
    channel: Annotated[str | None, typer.Option(help="EXR channel (default: the first).")] = None,
    bits: Annotated[
        int | None,
        typer.Option(
            help="Significant bits per pixel (e.g. 12 for 12-bit data in 16-bit files): full scale."
        ),
    ] = None,
    exclude: Annotated[str | None, typer.Option(help="Comma-separated extractors to leave out.")] = None,
    timeout: Annotated[
        float, typer.Option(help="Seconds per frame for an isolated extractor.")
    ] = DEFAULT_TIMEOUT_S,
    memory_limit: Annotated[
        float | None, typer.Option(help="MiB an isolated extractor call may add (default 2048).")
    ] = DEFAULT_MEMORY_MB,
    report: Annotated[bool, typer.Option(help="Write OUT/report.html and OUT/report.md.")] = True,
):
    """Run the extractors on camera images: profiles.csv, detection and agreement, scores with
    --truth, a range image for a scan with --calibration, and a report."""
    from bench.model.truthtable import TruthTable
    from bench.model.user_calibration import CalibrationFileError, load_calibration
    from bench.pipeline.jobs import extract as ex

    if not step > 0:
        raise UserError(f"--step must be > 0 mm, got {step}")
    if bits is not None and not 1 <= bits <= 32:
        raise UserError(f"--bits must be 1..32, got {bits}")
    names = _extractor_names(extractors, exclude)
    options = _runner_options(timeout, memory_limit)
    try:
        cal = load_calibration(calibration) if calibration is not None else None
        table = None
        if truth is not None:
            try:
                table = TruthTable.read(truth)
            except (OSError, ValueError) as exc:
                raise UserError(f"--truth {truth}: {exc}") from None
        frames = ex.load_images(ex.collect_paths(images), channel=channel, bits=bits)
        region = ex.parse_roi(roi)
        out = _output_dir(out)
        with Progress() as progress:
            result = ex.run_extract(
                frames,
                names,
                calibration=cal,
                truth=table,
                roi=region,
                step_mm=step,
                runner_options=options,
                progress=progress,
            )
    except (ex.ExtractInputError, CalibrationFileError) as exc:
        raise UserError(str(exc)) from None
    inputs = {
        "images": [str(p) for p in images],
        "frames": len(frames),
        "calibration": str(calibration) if calibration else None,
        "truth": str(truth) if truth else None,
        "roi": roi,
        "step_mm": step,
        "bits": bits,
    }
    ex.write_extract(result, out, calibration=cal, inputs=inputs, step_mm=step)
    _print_detection(result)
    if result.scores is not None:
        _print_summary({"extract": result.scores})
    _print_reasons(result.outcomes)
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    if report:
        from bench.reporting.extract_report import write_extract_report

        paths = write_extract_report(out, result, truth=table, inputs=inputs)
        typer.echo(f"report: {paths[0]}", err=True)
    typer.echo(f"extract: {len(frames)} frame(s), {len(names)} extractor(s) -> {out}", err=True)
    if all(o["status"] != "ok" for by in result.outcomes.values() for o in by.values()):
        _fail("no extractor produced a result", code=1)


def _print_detection(result) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table("image", "extractor", "status", "detected", "clipped cols", "ms/frame")
    for r in result.detection:
        rate = r["detection_rate"]
        table.add_row(
            escape(r["image"]),
            escape(r["extractor"]),
            r["status"],
            "" if rate != rate else f"{rate:.1%} ({r['detected']}/{r['columns']})",
            str(r["clipped_columns"]),
            "" if r["ms_per_frame"] != r["ms_per_frame"] else f"{r['ms_per_frame']:.2f}",
        )
    console = Console(width=200 if not sys.stdout.isatty() else None)
    console.print(table)
    if result.agreement:
        agree = Table("image", "extractor a", "extractor b", "columns both", "median |Δrow| px")
        for r in result.agreement:
            m = r["median_abs_drow_px"]
            agree.add_row(
                escape(r["image"]),
                escape(r["extractor_a"]),
                escape(r["extractor_b"]),
                str(r["columns_both"]),
                "" if m != m else f"{m:.3f}",
            )
        console.print(agree)


def _write_report_if_changed(out: Path) -> None:
    """Draw OUT/report.{html,md} unless its inputs are exactly those of the existing report."""
    from bench.reporting.freshness import write_report_if_changed

    try:
        state, path = write_report_if_changed(out)
    except Exception as exc:
        # Imported only here: the report module pulls in matplotlib, which a warm run whose
        # report is unchanged never needs.
        from bench.reporting.report import ReportError

        if not isinstance(exc, ReportError):
            raise
        typer.echo(f"laserbench: warning: no report: {exc}", err=True)  # the tables stand alone
        return
    typer.echo(f"report: {path}" + (" (inputs unchanged)" if state == "unchanged" else ""), err=True)


@app.command()
@_guard
def experiment(
    name: Annotated[str, typer.Argument(help="segments, repeatability, exposure or chapter.")],
    scene_: Annotated[
        str | None, typer.Argument(metavar="[SCENE]", help="Scene file or name (not for chapter).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default results/experiments; tables go to OUT/<scene>/; "
            "chapter: OUT itself, default results/experiments/chapter)."
        ),
    ] = None,
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractor names (default: all).")
    ] = None,
    variant: Annotated[str | None, typer.Option(help="Mitsuba variant.")] = None,
    seed: Annotated[int | None, typer.Option(help="Render seed.")] = None,
    set_: SetOption = None,
    workers: Annotated[
        int | None,
        typer.Option(help="repeatability/exposure: run the cells on a local Dask cluster of N workers."),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="repeatability/exposure: run the cells on this Dask scheduler.")
    ] = None,
):
    """Rerun an experiment (CSV + Markdown): per-segment table, repeatability, exposure sweep, or
    the textbook chapter's experiments with its own methods (chapter.csv, chapter.md)."""
    from bench.pipeline.experiments.catalog import EXPERIMENTS
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene as scenes
    from extractors import registry

    known = (*EXPERIMENTS, "chapter")
    if name not in known:
        raise UserError(f"unknown experiment {name!r}; known: {', '.join(known)}")
    if name == "chapter":
        if scene_ is not None or extractors is not None:
            raise UserError(
                "experiment chapter takes no SCENE or --extractors: it runs the chapter's methods "
                "(cog_window, gaussian) on the textbook frame and scan"
            )
        from bench.pipeline.experiments.chapter import run_chapter

        target = _output_dir(out or Path("results/experiments/chapter"))
        with Progress() as progress:
            rows = run_chapter(target, progress=progress)
        typer.echo(f"chapter: {len(rows)} rows -> {target / 'chapter.csv'}", err=True)
        return
    if scene_ is None:
        raise UserError(f"experiment {name} needs a SCENE")
    source = scenes.resolve(scene_)
    overrides = scenes.parse_overrides(source, set_)
    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    target = _output_dir((out or Path("results/experiments")) / source.name)
    with Progress() as progress:
        progress(f"{source.name}: frame")
        frame = produce_frame(source, seed=seed, variant=variant, params=overrides)
        progress(f"{name}: running")
        rows = _experiment_on_engine(name, frame, names, target, workers, scheduler)
    typer.echo(f"{name} on {source.name}: {len(rows)} rows -> {target}", err=True)


def _experiment_on_engine(name, frame, names, target, workers, scheduler):
    """The re-exposure experiments are sweeps: their cells run here or on a Dask cluster."""
    import contextlib

    from bench.pipeline.experiments.catalog import run_experiment
    from bench.pipeline.sweep.engine import SweepError, dask_client

    _positive("--workers", workers)
    if name == "segments" or (workers is None and scheduler is None):
        return run_experiment(name, frame, names, target)
    with contextlib.ExitStack() as stack:
        try:
            client = stack.enter_context(dask_client(scheduler, workers))
        except SweepError as exc:
            raise UserError(str(exc)) from None
        return run_experiment(name, frame, names, target, client=client)


@app.command()
@_guard
def scan(
    scene_: Annotated[str, typer.Argument(metavar="SCENE", help="Scene file or name.")],
    frames: Annotated[int, typer.Option(help="Number of frames (profiles).")] = 200,
    step: Annotated[
        float | None, typer.Option(help="Belt travel between frames, mm (default: the scene's).")
    ] = None,
    extractor: Annotated[str, typer.Option(help="Extractor for the profiles.")] = "gaussian",
    threshold: Annotated[
        float | None,
        typer.Option(help="Peak strength threshold, counts above background (default: the extractor's)."),
    ] = None,
    start: Annotated[
        float | None, typer.Option(help="Objects' y shift at frame 0, mm (default: centred).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/scan"),
    spp: Annotated[int | None, typer.Option(help="Samples per pixel (default: the scene's).")] = None,
    variant: Annotated[str | None, typer.Option(help="Mitsuba variant.")] = None,
    cache: Annotated[Path | None, typer.Option(help="Render cache folder (env LASERBENCH_CACHE).")] = None,
    set_: SetOption = None,
):
    """Scan under motion: range image (PNG16 + JSON, EXR), truth range image, point cloud, scores."""
    from bench.pipeline.frames import render_cache
    from bench.pipeline.jobs.scan import ScanError, check_scan_args, run_scan, write_scan
    from bench.render import scene as scenes
    from extractors import registry

    try:
        check_scan_args(frames=frames, step_mm=step, start_mm=start, threshold=threshold)
    except ScanError as exc:
        raise UserError(str(exc)) from None
    _positive("--spp", spp)
    (name,) = registry.resolve_list(extractor)[:1]
    source = scenes.resolve(scene_)
    if source.kind == "analytic":
        raise UserError(f"{source.name} is an analytic single-frame scene; scans need a Mitsuba scene")
    overrides = scenes.parse_overrides(source, set_)
    out = _output_dir(out)
    root = render_cache.cache_dir(cache)
    try:
        with _scan_progress(frames) as advance:
            result = run_scan(
                source,
                frames=frames,
                step_mm=step,
                extractor=name,
                threshold=threshold,
                start_mm=start,
                variant=variant,
                spp=spp,
                cache_root=root,
                progress=advance,
                params=overrides,
            )
    except ScanError as exc:
        raise UserError(str(exc)) from None
    write_scan(
        result,
        out,
        source=source,
        extractor=name,
        step_mm=step or result.range_image.resolution_y,
        overrides=overrides,
    )
    s = result.scores
    typer.echo(
        f"{source.name}: {frames} frames in {result.timings['total_s']:.1f} s "
        f"({result.timings['cache_hits']} cached); mean |err| {_mm(s['mean_abs_mm'], 3)}, "
        f"false holes {s['false_holes']}, filled holes {s['filled_holes']} "
        f"(outside {s['edge_pixels']} edge px)"
        + "".join(
            f"; {name} top {_mm(o['top_mm'], 2)} (true {o['truth_top_mm']:.2f})"
            for name, o in s["objects"].items()
        )
        + f" -> {out}",
        err=True,
    )
    failed = s.get("extractor_failures", {})
    if failed.get("by_status"):
        counts = ", ".join(f"{n} {status}" for status, n in sorted(failed["by_status"].items()))
        typer.echo(
            f"laserbench: warning: {name} gave no profile on {counts} of {frames} frames "
            f"({failed['first_message']}); those rows of the range image are invalid",
            err=True,
        )
    probe = s.get("interreflection")
    if probe and probe["declared_depth"] == 1 and not probe["negligible"]:
        typer.echo(
            f"warning: {source.name} renders direct light only (max_depth 1); a depth-{probe['compared'][1]} "
            f"probe finds interreflected laser light of up to {probe['max_counts']:.0f} counts in "
            f"{probe['pixels_over']} px, which this scan leaves out; to include it, "
            + _max_depth_advice(source, probe["compared"][1]),
            err=True,
        )
    elif probe and probe["depth"] < probe["declared_depth"]:
        typer.echo(
            f"note: {source.name}'s bounces beyond the first add < 0.5 counts anywhere: scanned with "
            "direct light only, in the laser band",
            err=True,
        )


def _max_depth_advice(source, depth: int) -> str:
    """What to change so a scan renders ``depth`` bounces: --set when the scene declares
    max_depth, else the integrator line of its file."""
    from bench.render import scene as scenes

    if "max_depth" in scenes.scene_defaults(source):
        return f"rerun with --set max_depth={depth}"
    return f"set the laser_split integrator's max_depth to {depth} in {source.path}"


def _mm(value: float, digits: int) -> str:
    """A height for the summary line; NaN (nothing measured) says so instead of printing nan."""
    return f"{value:.{digits}f} mm" if value == value else "none (no valid point)"


class _scan_progress:
    """A rich progress bar with ETA on an interactive stderr; a no-op otherwise."""

    def __init__(self, total: int):
        self.total = total
        self._progress = None

    def __enter__(self):
        if _interactive():
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(
                TextColumn("scan"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeRemainingColumn(),
                transient=True,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task("scan", total=self.total)
        return self.advance

    def advance(self, done: int, total: int) -> None:
        if self._progress:
            self._progress.update(self._task, completed=done)

    def __exit__(self, *exc):
        if self._progress:
            self._progress.__exit__(*exc)


def _frame_getter(variant, cache_dir, *, seed=None, overrides=None):
    """``source -> (frame, content key)`` through the render cache (no Mitsuba import on a hit).

    ``overrides``: ``{scene name: parse_overrides(...)}`` (``--set``); ``seed``: ``--seed``.
    """
    from bench.pipeline.frames import cached_frames
    from bench.pipeline.frames import render_cache as cache

    root = cache.cache_dir(cache_dir)

    def get(source):
        params = (overrides or {}).get(source.name) or None
        frame, key, _ = cached_frames.scene_frame(
            source, root=root, variant=variant, seed=seed, params=params
        )
        return frame, key

    return get


def _print_summary(results: dict, gross_px: float = 1.0) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        "scene",
        "extractor",
        "status",
        "segment",
        "n",
        "mean |err| px",
        "bias px",
        "median |err| px",
        f"gross (>{gross_px:g} px)",
        "inlier rms px",
        "inlier bias px",
        "valid",
        "false det",
        "ms/frame",
    )

    from rich.markup import escape

    def cell(r: dict, key: str, fmt: str = "{:.3f}") -> str:
        v = r.get(key)
        return "" if v is None or v != v else fmt.format(v)

    for rows in results.values():
        for r in rows:
            f = functools.partial(cell, r)
            table.add_row(
                r["scene"],
                escape(r["extractor"]),  # "cog[half_width=3]" is not rich markup
                r["status"],
                r["segment"],
                str(r["n"]),
                f("mean_abs_px"),
                f("bias_px"),
                f("median_abs_px"),
                f("gross_errors", "{:.0f}"),
                f("inlier_rms_px"),
                f("inlier_bias_px"),
                f("valid_rate", "{:.0%}"),
                f("false_detect_rate", "{:.0%}"),
                f("ms_per_frame", "{:.2f}"),
            )
    Console(width=200 if not sys.stdout.isatty() else None).print(table)


def _print_reasons(outcomes: dict) -> None:
    """Under the table: why every extractor that is not ``ok`` is not (signal, exception, limit)."""
    lines = [
        f"  {scene} / {name}: {o['status']}: {o.get('message') or 'no reason recorded'}"
        for scene, by_name in outcomes.items()
        for name, o in by_name.items()
        if o.get("status") != "ok"
    ]
    if lines:
        typer.echo("not ok:\n" + "\n".join(lines))


@app.command()
@_guard
def report(
    results: Annotated[Path, typer.Argument(help="Results folder written by `laserbench run`.")] = Path(
        "results"
    ),
):
    """Write RESULTS/report.html (self-contained) and RESULTS/report.md with figures."""
    from bench.reporting.report import ReportError, write_report

    if not results.is_dir():
        raise UserError(f"results folder not found: {results}")
    try:
        paths = write_report(results)
    except ReportError as exc:
        raise UserError(str(exc)) from None
    typer.echo(f"report: {', '.join(str(p) for p in paths)}", err=True)


@app.command()
@_guard
def design(
    out: Annotated[Path, typer.Argument(metavar="DIR", help="Folder for scene.xml, scene.py, design.json.")],
    part: Annotated[Path, typer.Option(help="The part's mesh file (any format trimesh reads).")],
    units: Annotated[str, typer.Option(help="Length unit of the mesh file: mm, cm, m or inch.")] = "mm",
    angle: Annotated[float, typer.Option(help="Triangulation angle between laser and camera, deg.")] = 30.0,
    standoff: Annotated[float, typer.Option(help="Camera and laser distance to mid-range, mm.")] = 300.0,
    fov: Annotated[
        float | None, typer.Option(help="Field of view along the line, mm (default 2x the part).")
    ] = None,
    range_: Annotated[
        float | None,
        typer.Option("--range", help="Measuring range above the belt, mm (default 2x the part)."),
    ] = None,
    focal: Annotated[float | None, typer.Option(help="Focal length, mm (default: from --fov).")] = None,
    pixel: Annotated[float, typer.Option(help="Pixel pitch, um.")] = 6.0,
    width: Annotated[int, typer.Option(help="Sensor width, px.")] = 640,
    height: Annotated[int, typer.Option(help="Sensor height, px.")] = 480,
):
    """Design a sensor scene from datasheet figures and a part: scene.xml, scene.py, design.json."""
    import warnings

    from bench.pipeline.jobs.design import Datasheet, DesignError
    from bench.pipeline.jobs.design import design as make_design

    sheet = Datasheet(part, units, angle, standoff, fov, range_, focal, pixel, width, height)
    out = _output_dir(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            doc = make_design(sheet, out)
        except DesignError as exc:
            raise UserError(str(exc)) from None
    for w in caught:
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    near, far = doc["rows_of_range"]
    typer.echo(
        f"design: tilt {doc['tilt_deg']:.3f} deg, focus {doc['focus_distance_mm']:.2f} mm, "
        f"f {doc['focal_length_mm']:.2f} mm, {doc['sensitivity_px_per_mm']:.3f} px/mm at mid-range, "
        f"{doc['mm_per_px_x']:.4f} mm/px along the line, range on rows {near:.1f} (near) .. {far:.1f} (far), "
        f"exposure auto (estimate {doc['exposure_time_us']:.0f} us), depth of field "
        f"{doc['depth_of_field']['dof_mm']:.2f} mm, speckle depth uncertainty "
        f"{doc['speckle_depth_uncertainty_mm'] * 1e3:.1f} um -> {out}",
        err=True,
    )


@app.command()
@_guard
def calibrate(
    scene_: Annotated[
        str, typer.Argument(metavar="SCENE", help="A step target scene (e.g. calibration_steps).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/calibrate"),
):
    """Fit the image <-> laser-plane mapping from a step target; report the back-projection error."""
    from bench.pipeline.jobs.calibrate import CalibrationError, calibrate_scene
    from bench.render import scene as scenes

    source = scenes.resolve(scene_)
    out = _output_dir(out)
    try:
        result = calibrate_scene(source, out)
    except CalibrationError as exc:  # a scene without a target, a line not found: the user's input
        raise UserError(str(exc)) from None
    typer.echo(f"calibrate {source.name}: {result}", err=True)


_register_groups()


#: Options whose value is a folder: an empty value is a mistake, never "the current folder".
_PATH_OPTIONS = ("--out", "--cache")


def _empty_path_option(argv: list[str]) -> str:
    """The first folder option given an empty value (``--out ''`` or ``--out=``), else ""."""
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        for option in _PATH_OPTIONS:
            if arg == f"{option}=" or (arg == option and i + 1 < len(argv) and argv[i + 1] == ""):
                return option
    return ""


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"laserbench: warning: {message}\n"


def main() -> None:
    """Console entry point: usage mistakes (bad option values, unknown options) as one line too."""
    import warnings

    warnings.formatwarning = _one_line_warning  # a scene's warning is one line, like an error
    # typer vendors click; its UsageError is the public BadParameter's base class.
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)  # see bench/cli/__init__.py
    usage_error = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
    empty = _empty_path_option(sys.argv[1:])
    if empty:
        # Path('') is '.': an empty --out would write into the current folder.
        typer.echo(f"laserbench: error: {empty} needs a folder, got ''", err=True)
        sys.exit(2)
    try:
        result = app(standalone_mode=False)
    except KeyboardInterrupt:  # while typer builds the command, before any command runs
        result = 130
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except usage_error as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `laserbench`: the help text
            typer.echo(exc.format_message(), err=True)
            sys.exit(2)
        command = exc.ctx.command_path if exc.ctx else "laserbench"
        message = " ".join(exc.format_message().split())
        typer.echo(f"laserbench: error: {message} (see '{command} --help')", err=True)
        sys.exit(2)
    except typer.Abort:
        typer.echo("laserbench: error: aborted", err=True)
        sys.exit(130)
    if result == 130 and not _failed:  # typer turns Ctrl-C while parsing into a silent 130
        typer.echo("laserbench: error: interrupted", err=True)
    sys.exit(result if isinstance(result, int) else 0)


if __name__ == "__main__":
    main()

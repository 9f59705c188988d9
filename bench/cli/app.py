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

    app.add_typer(perf_app, name="perf")


class UserError(Exception):
    """A mistake in the user's input: printed as one line, exit code 2."""


def _fail(message: str, code: int = 2):
    typer.echo(f"laserbench: error: {message}", err=True)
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
    from bench import imageio

    try:
        return imageio.writable_dir(path)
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
            _fail(str(exc))
        except KeyboardInterrupt:
            _fail("interrupted; outputs written so far are complete files", code=130)
        except (typer.Exit, typer.Abort):
            raise
        except Exception as exc:  # a bench bug: one line for the user, the traceback on request
            if os.environ.get("LASERBENCH_DEBUG"):
                raise
            from bench.render.scene import one_line

            _fail(
                f"internal error: {type(exc).__name__}: {one_line(str(exc))} "
                "(LASERBENCH_DEBUG=1 shows the traceback)",
                code=1,
            )

    return wrapper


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
):
    """Render one frame: frame.png, radiance.exr, truth.csv, calibration.json, meta.json."""
    from bench.pipeline.frame import produce_frame, write_frame
    from bench.render import scene as scenes

    _positive("--spp", spp)
    if seed is not None and seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    source = scenes.resolve(scene)
    out = _output_dir(out)
    with Progress() as progress:
        progress(f"loading {source.name}")
        frame = produce_frame(source, spp=spp, seed=seed, variant=variant, progress=progress)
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
def list_extractors():
    """List installed extractors: name, description, reference."""
    import warnings

    from rich.console import Console
    from rich.table import Table

    from extractors import registry

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = registry.describe_all()
    for w in caught:
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    table = Table("name", "kind", "description", "reference", show_lines=False)
    for r in rows:
        kind = "built-in" if r["builtin"] else "plugin"
        desc = r["description"] if not r["error"] else f"BROKEN: {r['error']}"
        table.add_row(r["name"], kind, desc, r["reference"])
    Console(width=200 if not sys.stdout.isatty() else None).print(table)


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
):
    """The main job: render each scene, run every extractor, score, write tables, print a summary."""
    from bench.pipeline.suite import DEFAULT_SUITE, run_suite
    from bench.render import scene as scenes
    from extractors import registry

    sources = [scenes.resolve(s) for s in (scenes_ or DEFAULT_SUITE)]
    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    out = _output_dir(out)
    get_frame = _frame_getter(variant, cache)
    from bench.pipeline import cache as render_cache

    with Progress() as progress:
        results = run_suite(
            sources,
            names,
            out,
            get_frame=get_frame,
            progress=progress,
            cache_root=render_cache.cache_dir(cache),
        )
    _print_summary(results)
    if all(r["status"] != "ok" for rows in results.values() for r in rows):
        _fail("no extractor produced a result", code=1)
    if report:
        _write_report_if_changed(out)


def _write_report_if_changed(out: Path) -> None:
    """Draw OUT/report.{html,md} unless its inputs are exactly those of the existing report."""
    from bench import imageio
    from bench.pipeline.suite import report_inputs_digest

    stamp = out / ".report-inputs.sha256"
    digest = report_inputs_digest(out)
    current = all((out / n).is_file() for n in ("report.html", "report.md"))
    if current and stamp.is_file() and stamp.read_text().strip() == digest:
        typer.echo(f"report: {out / 'report.html'} (inputs unchanged)", err=True)
        return
    from bench.reporting.report import ReportError, write_report

    try:
        paths = write_report(out)
    except ReportError as exc:  # the tables stand on their own
        typer.echo(f"laserbench: warning: no report: {exc}", err=True)
        return
    imageio.write_text(stamp, digest + "\n")
    typer.echo(f"report: {paths[0]}", err=True)


@app.command()
@_guard
def experiment(
    name: Annotated[str, typer.Argument(help="segments, repeatability or exposure.")],
    scene_: Annotated[str, typer.Argument(metavar="SCENE", help="Scene file or name.")],
    out: Annotated[Path, typer.Option(help="Output folder (tables go to OUT/<scene>/).")] = Path(
        "results/experiments"
    ),
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractor names (default: all).")
    ] = None,
    variant: Annotated[str | None, typer.Option(help="Mitsuba variant.")] = None,
    seed: Annotated[int | None, typer.Option(help="Render seed.")] = None,
    workers: Annotated[
        int | None,
        typer.Option(help="repeatability/exposure: run the cells on a local Dask cluster of N workers."),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="repeatability/exposure: run the cells on this Dask scheduler.")
    ] = None,
):
    """Rerun an experiment (CSV + Markdown): per-segment table, repeatability, exposure sweep."""
    from bench.pipeline.experiments import EXPERIMENTS
    from bench.pipeline.frame import produce_frame
    from bench.render import scene as scenes
    from extractors import registry

    if name not in EXPERIMENTS:
        raise UserError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    source = scenes.resolve(scene_)
    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    target = _output_dir(out / source.name)
    with Progress() as progress:
        progress(f"{source.name}: frame")
        frame = produce_frame(source, seed=seed, variant=variant)
        progress(f"{name}: running")
        rows = _experiment_on_engine(name, frame, names, target, workers, scheduler)
    typer.echo(f"{name} on {source.name}: {len(rows)} rows -> {target}", err=True)


def _experiment_on_engine(name, frame, names, target, workers, scheduler):
    """The re-exposure experiments are sweeps: their cells run here or on a Dask cluster."""
    import contextlib

    from bench.pipeline.experiments import run_experiment
    from bench.pipeline.sweep import SweepError, dask_client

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
):
    """Scan under motion: range image (PNG16 + JSON, EXR), truth range image, point cloud, scores."""
    from bench.pipeline import cache as render_cache
    from bench.pipeline.scan import ScanError, run_scan, write_scan
    from bench.render import scene as scenes
    from extractors import registry

    if frames <= 0:
        raise UserError(f"--frames must be > 0, got {frames}")
    if step is not None and not step > 0:
        raise UserError(f"--step must be > 0 mm, got {step}")
    _positive("--spp", spp)
    (name,) = registry.resolve_list(extractor)[:1]
    source = scenes.resolve(scene_)
    if source.kind == "analytic":
        raise UserError(f"{source.name} is an analytic single-frame scene; scans need a Mitsuba scene")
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
            )
    except ScanError as exc:
        raise UserError(str(exc)) from None
    write_scan(result, out, source=source, extractor=name, step_mm=step or result.range_image.resolution_y)
    s = result.scores
    typer.echo(
        f"{source.name}: {frames} frames in {result.timings['total_s']:.1f} s "
        f"({result.timings['cache_hits']} cached); mean |err| {s['mean_abs_mm']:.3f} mm, "
        f"false holes {s['false_holes']}, filled holes {s['filled_holes']}"
        + "".join(
            f"; {name} top {o['top_mm']:.2f} mm (true {o['truth_top_mm']:.2f})"
            for name, o in s["objects"].items()
        )
        + f" -> {out}",
        err=True,
    )
    probe = s.get("interreflection")
    if probe and probe["declared_depth"] == 1 and not probe["negligible"]:
        typer.echo(
            f"warning: {source.name} renders direct light only (max_depth 1); a depth-{probe['compared'][1]} "
            f"probe finds interreflected laser light of up to {probe['max_counts']:.0f} counts in "
            f"{probe['pixels_over']} px, which this scan leaves out",
            err=True,
        )
    elif probe and probe["depth"] < probe["declared_depth"]:
        typer.echo(
            f"note: {source.name}'s bounces beyond the first add < 0.5 counts anywhere: scanned with "
            "direct light only, in the laser band",
            err=True,
        )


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


def _frame_getter(variant, cache_dir):
    """Frames from the render cache when present (no Mitsuba import), else rendered and stored."""
    from bench.pipeline import cache
    from bench.pipeline.frame import frame_key, produce_frame

    root = cache.cache_dir(cache_dir)

    def get(source):
        key = frame_key(source, variant=variant)
        frame = cache.load(key, root=root)
        if frame is None:
            frame = produce_frame(source, variant=variant)
            try:
                cache.store(key, frame, root=root)
            except OSError as exc:  # an unwritable cache costs speed, not results
                typer.echo(
                    f"laserbench: warning: render cache {root} not writable ({exc.strerror})", err=True
                )
        return frame, key

    return get


def _print_summary(results: dict) -> None:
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
        "valid",
        "false det",
        "ms/frame",
    )

    def cell(r: dict, key: str, fmt: str = "{:.3f}") -> str:
        v = r.get(key)
        return "" if v is None or v != v else fmt.format(v)

    for rows in results.values():
        for r in rows:
            f = functools.partial(cell, r)
            table.add_row(
                r["scene"],
                r["extractor"],
                r["status"],
                r["segment"],
                str(r["n"]),
                f("mean_abs_px"),
                f("bias_px"),
                f("valid_rate", "{:.0%}"),
                f("false_detect_rate", "{:.0%}"),
                f("ms_per_frame", "{:.2f}"),
            )
    Console(width=200 if not sys.stdout.isatty() else None).print(table)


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
def calibrate(
    scene_: Annotated[
        str, typer.Argument(metavar="SCENE", help="A step target scene (e.g. calibration_steps).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/calibrate"),
):
    """Fit the image <-> laser-plane mapping from a step target; report the back-projection error."""
    from bench.pipeline.calibrate import calibrate_scene
    from bench.render import scene as scenes

    source = scenes.resolve(scene_)
    out = _output_dir(out)
    result = calibrate_scene(source, out)
    typer.echo(f"calibrate {source.name}: {result}", err=True)


_register_groups()


def main() -> None:
    """Console entry point: usage mistakes (bad option values, unknown options) as one line too."""
    # typer vendors click; its UsageError is the public BadParameter's base class.
    usage_error = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
    try:
        result = app(standalone_mode=False)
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
    sys.exit(result if isinstance(result, int) else 0)


if __name__ == "__main__":
    main()

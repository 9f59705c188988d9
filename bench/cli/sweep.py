"""``laserbench sweep SPEC.toml --out DIR``: parse, call :func:`~bench.pipeline.sweep.engine.run_sweep`,
print the summary and draw the report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.main import fail
from bench.errors import UserInputError

app = typer.Typer()


@app.command()
def sweep(
    spec_file: Annotated[Path, typer.Argument(metavar="SPEC.toml", help="Sweep spec (see docs/sweeps.md).")],
    out: Annotated[
        Path, typer.Option(help="Output folder (sweep.csv, sweep.parquet, sweep.json, report).")
    ] = Path("out/sweep"),
    scheduler: Annotated[
        str | None,
        typer.Option(help="Address of a running Dask scheduler (tcp://HOST:8786); default: a local cluster."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(min=1, help="Worker processes of the local cluster (default: the CPU cores)."),
    ] = None,
    variant: Annotated[str | None, typer.Option(help="Mitsuba variant (default: this machine's).")] = None,
    cache: Annotated[
        Path | None,
        typer.Option(
            help="Render cache folder, used by every worker (default: each worker's LASERBENCH_CACHE)."
        ),
    ] = None,
    report: Annotated[bool, typer.Option(help="Write OUT/report.html and OUT/report.md.")] = True,
    dashboard: Annotated[
        bool,
        typer.Option(
            help="Serve the local cluster's Dask dashboard and print its address (~1 s of start-up)."
        ),
    ] = False,
):
    """Run a parameter sweep (grid x zip x seeds x scenes) on Dask; resumable; one tidy table."""
    from bench import fileio, settings
    from bench.cli.options import output_dir
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.sweep.engine import run_sweep
    from bench.pipeline.sweep.spec import load_spec

    if workers is not None and scheduler is not None:
        raise UserInputError("--workers sizes the local cluster; it cannot be combined with --scheduler")
    settings.render_threads()  # a bad $LASERBENCH_RENDER_THREADS stops here, not in every cell
    spec = load_spec(spec_file)

    def started(info: dict) -> None:
        if info.get("scheduler"):
            typer.echo(
                f"sweep: {info['workers']} worker(s) on {info['scheduler']}"
                + (f"; dashboard {info['dashboard']}" if info.get("dashboard") else ""),
                err=True,
            )

    if report:
        _preload_report()
    existed = Path(out).exists()
    out = output_dir(out)
    # One sweep at a time per folder, tables and report alike: two specs writing one --out would
    # leave the tables of one beside the report of the other.
    try:
        with fileio.folder_lock(out, "sweep"):
            with ProgressDisplay("sweep") as progress:
                summary, rows = run_sweep(
                    spec,
                    out,
                    scheduler=scheduler,
                    workers=workers,
                    variant=variant,
                    cache=str(cache) if cache is not None else None,
                    on_start=started,
                    on_progress=progress.count,
                    dashboard=dashboard,
                )
            pages = _report(out, rows, summary) if report else []
    except BaseException:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a sweep that never started leaves no folder behind
        raise
    c = summary["cells"]
    typer.echo(
        f"sweep: {c['total']} cells ({c['computed_now']} computed, {c['reused']} already done, "
        f"{c['failed']} failed) in {summary['wall_s']:.1f} s -> {out / 'sweep.csv'}"
        + (f"; report {pages[0]}" if pages else ""),
        err=True,
    )
    for f in summary["failed"][:5]:
        typer.echo(f"sweep: failed: {f['cell']}: {f['error']}", err=True)
    if c["total"] and c["failed"] == c["total"]:
        fail("every cell failed", code=1)


def _preload_report() -> None:
    """Import the report's drawing code (matplotlib: ~0.5 s on 2 cores) on a daemon thread while
    the cells run and this process mostly waits for them, instead of after the last one. A failed
    import is left for :func:`_report` to raise."""
    import threading

    def load():
        try:
            from bench.reporting import sweep_report  # noqa: F401
        except Exception:  # noqa: BLE001 - _report imports it again and says what is wrong
            pass

    threading.Thread(target=load, name="report-preload", daemon=True).start()


def _report(out: Path, rows: list, summary: dict) -> list[Path]:
    """Draw the report unless the table and the report code are those it was last drawn from (a
    re-run of a finished sweep then costs only start-up)."""
    import hashlib

    from bench import fileio
    from bench.reporting import sweep_report

    h = hashlib.sha256((out / "sweep.csv").read_bytes())
    h.update(Path(sweep_report.__file__).read_bytes())
    stamp, digest = out / ".report-inputs.sha256", h.hexdigest()
    pages = [out / "report.html", out / "report.md"]
    if all(p.is_file() for p in pages) and stamp.is_file() and stamp.read_text().strip() == digest:
        return pages
    pages = sweep_report.write_sweep_report(out, rows, summary)
    fileio.write_text(stamp, digest + "\n")
    return pages

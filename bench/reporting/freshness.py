"""When the report must be drawn again: a digest of its inputs and of the code that draws them.

The report imports scoring, the runner's names, the truth table and more, so the code part of the
digest is every module of the reporting layer and of every layer below it (all of ``bench`` but
the CLI): derived from the package tree, never from a hand-written list.
"""

from __future__ import annotations

from pathlib import Path

#: Layers the report does not depend on (it never imports the command line).
NOT_REPORT_CODE = ("cli",)


def report_code_files() -> list[Path]:
    """Every ``bench`` module the report can import (sorted)."""
    bench_root = Path(__file__).resolve().parents[1]
    return sorted(
        p for p in bench_root.rglob("*.py") if p.relative_to(bench_root).parts[0] not in NOT_REPORT_CODE
    )


def write_report_if_changed(out: Path) -> tuple[str, Path | None]:
    """Draw OUT/report.{html,md} unless its inputs are exactly those of the existing report.

    Returns ``("unchanged" | "written", path of report.html)``; raises ``ReportError`` when there
    is nothing to report.
    """
    from bench import fileio

    stamp = out / ".report-inputs.sha256"
    digest = report_inputs_digest(out)
    # The report itself is checked too: an emptied or edited report.html is drawn again.
    if stamp.is_file() and stamp.read_text().split() == [digest, report_digest(out)]:
        return "unchanged", out / "report.html"
    from bench.reporting.report import write_report  # matplotlib: only when drawing

    paths = write_report(out)
    fileio.write_text(stamp, f"{digest}\n{report_digest(out)}\n")
    return "written", paths[0]


def report_digest(out: Path) -> str:
    """sha256 of report.html and report.md as they are now ("missing" when either is absent)."""
    import hashlib

    h = hashlib.sha256()
    for name in ("report.html", "report.md"):
        try:
            h.update(hashlib.sha256((out / name).read_bytes()).digest())
        except OSError:
            return "missing"
    return h.hexdigest()


def report_inputs_digest(out: Path) -> str:
    """Hash of everything the report reads (tables, frames, truth, experiments, perf, scan) and of
    the code that draws it (:func:`report_code_files`), so an unchanged results folder does not
    have its report drawn again."""
    import hashlib

    h = hashlib.sha256()
    for path in report_code_files():
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    patterns = (
        "*/scores.csv",
        "*/frame.png",
        "*/truth.csv",
        "*/calibration.json",
        "experiments/**/*.csv",
        "perf/perf.json",
        "scan/range.*",
        "scan/truth_range.exr",
        "scan/scan_scores.json",
    )
    for pattern in patterns:
        for path in sorted(out.glob(pattern)):
            h.update(str(path.relative_to(out)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()

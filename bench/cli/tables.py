"""The console tables the commands print on stdout (rich).

On a terminal they take its width; piped, they are 200 columns wide so rows do not wrap in logs.
Every cell that comes from the user or a plugin (extractor specs such as ``cog[half_width=3]``,
file names, descriptions) is escaped: it is not rich markup.
"""

from __future__ import annotations

import sys

import typer


def console():
    """A stdout console: the terminal's width, or 200 columns when piped."""
    from rich.console import Console

    return Console(width=200 if not sys.stdout.isatty() else None)


def _cell(row: dict, key: str, fmt: str = "{:.3f}") -> str:
    """``row[key]`` formatted; "" for a missing or NaN value (nothing measured)."""
    value = row.get(key)
    return "" if value is None or value != value else fmt.format(value)


def print_summary(results: dict, gross_px: float = 1.0) -> None:
    """The score table of ``run`` and ``extract --truth``: one line per (scene, extractor, segment).

    ``results``: ``{scene: [score row, ...]}`` as written to ``scores.csv``; ``gross_px`` is the
    gross-error threshold named in the header, px.
    """
    from rich.markup import escape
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
    for rows in results.values():
        for r in rows:
            table.add_row(
                escape(r["scene"]),
                escape(r["extractor"]),
                r["status"],
                r["segment"],
                str(r["n"]),
                _cell(r, "mean_abs_px"),
                _cell(r, "bias_px"),
                _cell(r, "median_abs_px"),
                _cell(r, "gross_errors", "{:.0f}"),
                _cell(r, "inlier_rms_px"),
                _cell(r, "inlier_bias_px"),
                _cell(r, "valid_rate", "{:.0%}"),
                _cell(r, "false_detect_rate", "{:.0%}"),
                _cell(r, "ms_per_frame", "{:.2f}"),
            )
    console().print(table)


def print_reasons(outcomes: dict) -> None:
    """Under the table: why every extractor that is not ``ok`` is not (signal, exception, limit).

    ``outcomes``: ``{scene or image: {extractor: {"status": ..., "message": ...}}}``.
    """
    lines = [
        f"  {scene} / {name}: {o['status']}: {o.get('message') or 'no reason recorded'}"
        for scene, by_name in outcomes.items()
        for name, o in by_name.items()
        if o.get("status") != "ok"
    ]
    if lines:
        typer.echo("not ok:\n" + "\n".join(lines))


def print_detection(result) -> None:
    """``extract``'s tables: detection per (image, extractor) and, with several extractors, their
    pairwise agreement (median |row difference| on the columns both detect)."""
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
            _cell(r, "ms_per_frame", "{:.2f}"),
        )
    out = console()
    out.print(table)
    if result.agreement:
        agree = Table("image", "extractor a", "extractor b", "columns both", "median |Δrow| px")
        for r in result.agreement:
            agree.add_row(
                escape(r["image"]),
                escape(r["extractor_a"]),
                escape(r["extractor_b"]),
                str(r["columns_both"]),
                _cell(r, "median_abs_drow_px"),
            )
        out.print(agree)


def print_extractors(rows: list[dict], *, params: bool = False) -> None:
    """``laserbench extractors``: name, kind, where it runs, description, reference; with
    ``params`` a second table of every parameter (default, type, meaning).

    ``rows``: :func:`extractors.registry.describe_all`'s records.
    """
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    piped = not sys.stdout.isatty()
    # Piped output: no box, no padding at the left edge and no wrapping (an unbounded width), so
    # every extractor is one line that starts with its name (grep, awk '{print $1}').
    style = {"box": None, "pad_edge": False} if piped else {}
    out = Console(width=100_000) if piped else Console()

    def table(*headers: str):
        t = Table(show_lines=False, **style)
        for h in headers:
            t.add_column(h, no_wrap=piped)
        return t

    listing = table("name", "kind", "runs", "description", "reference")
    for r in rows:
        listing.add_row(
            escape(r["name"]),
            "built-in" if r["builtin"] else "plugin",
            "in-process" if r["builtin"] else "isolated",
            escape(r["description"] if not r["error"] else f"BROKEN: {r['error']}"),
            escape(r["reference"]),
        )
    out.print(listing)
    if params:
        ptable = table("extractor", "parameter", "default", "type", "meaning")
        for r in rows:
            for p in r["parameters"]:
                ptable.add_row(
                    escape(r["name"]), p["name"], escape(repr(p["default"])), p["type"], escape(p["doc"])
                )
        out.print(ptable)
        out.print(
            "Set parameters in any extractor list: --extractors 'cog[half_width=3],gaussian[floor=0.01]'",
            markup=False,
        )

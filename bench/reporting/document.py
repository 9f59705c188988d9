"""The page layer every report shares: a document of blocks, drawn as HTML and as Markdown.

A report builds a :class:`Document` (headings, paragraphs, notes, :class:`Table` s and rows of
:class:`Figure` s) and :func:`write_pages` writes it into a folder:

``report.html``   self-contained: every figure embedded as a base64 ``data:image/png`` URI
``report.md``     the same blocks, figures linked as ``figures/<key>.png``
``figures/``      the PNGs

Text is escaped here, once: HTML through :func:`inline_html` (backtick spans become ``<code>``),
Markdown through :mod:`bench.markdown`. A name quoted in running text (a scene, an image, an
extractor) is wrapped in :func:`bench.markdown.name` by the section that writes it: both renderers
show it as written, never as a link or code span. The comparison report (:mod:`bench.reporting.report`), the
extract report and the sweep report all draw through this module.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench import fileio, markdown

__all__ = [
    "Document",
    "Figure",
    "Table",
    "inline_html",
    "make_figure",
    "plain",
    "render_html",
    "render_markdown",
    "slug",
    "write_pages",
]


@dataclasses.dataclass
class Figure:
    """One drawn figure.

    Attributes
    ----------
    key : str
        File stem (``figures/<key>.png``) and HTML anchor (``fig-<key>``); a :func:`slug`.
    title, caption : str
    png : bytes
        The encoded PNG.
    """

    key: str
    title: str
    png: bytes
    caption: str = ""


@dataclasses.dataclass
class Table:
    """A table of text cells.

    Attributes
    ----------
    header : list of str
    cells : list of list of str
        Rows of cells, as printed.
    best : set of (row, column)
        Cells to highlight (bold in Markdown, ``class="best"`` in HTML).
    numeric : set of int
        Right-aligned columns.
    """

    header: list[str]
    cells: list[list[str]]
    best: set[tuple[int, int]] = dataclasses.field(default_factory=set)
    numeric: set[int] = dataclasses.field(default_factory=set)


class Document:
    """Blocks shared by the HTML and Markdown renderers: ``blocks`` is a list of (kind, payload)
    with kind ``h2``/``h3``/... (text), ``p`` (text), ``note`` (text), ``table`` (:class:`Table`)
    or ``figures`` (list of :class:`Figure`); ``figures`` lists every figure in page order."""

    def __init__(self):
        self.blocks: list[tuple[str, Any]] = []
        self.figures: list[Figure] = []

    def heading(self, level: int, text: str) -> None:
        self.blocks.append((f"h{level}", text))

    def text(self, text: str) -> None:
        self.blocks.append(("p", text))

    def note(self, text: str) -> None:
        self.blocks.append(("note", text))

    def table(self, table: Table) -> None:
        self.blocks.append(("table", table))

    def figure_row(self, items: Sequence[Figure]) -> None:
        """Figures side by side (nothing is added for an empty row)."""
        items = list(items)
        if items:
            self.figures += items
            self.blocks.append(("figures", items))


def slug(text: str) -> str:
    """A file-name-safe key: runs of characters other than ``A-Za-z0-9_.-`` become ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def make_figure(key: str, title: str, fig, caption: str = "") -> Figure:
    """A matplotlib figure encoded as PNG (:func:`bench.reporting.figures.to_png`) under ``slug(key)``."""
    from bench.reporting import figures

    return Figure(slug(key), title, figures.to_png(fig), caption)


def plain(v: Any) -> str:
    """A value as table text: '' for None and NaN, floats to 6 significant digits, dicts as
    ``key value, ...`` (empty values left out)."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {plain(x)}" for k, x in v.items() if x not in (None, ""))
    return str(v)


# ---------------------------------------------------------------------------------- renderers

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:24px auto;max-width:1360px;
color:#222;padding:0 16px}
h1{font-size:1.6em}h2{border-bottom:2px solid #ccc;padding-bottom:4px;margin-top:2em}h3{margin-top:1.4em}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px}th{background:#f2f2f2}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.best{font-weight:bold;background:#d9f2d9}
.figs{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
figure{margin:0}figure img{max-width:100%;height:auto;border:1px solid #ddd;display:block}
figcaption{font-size:12px;color:#555;max-width:640px}
.note{background:#fff6d6;border-left:4px solid #e0b000;padding:6px 10px;margin:8px 0;font-size:14px}
code{background:#f4f4f4;padding:0 3px}
"""


def inline_html(text: str) -> str:
    """Escape for HTML, turning the authored `code` spans into <code>; a
    :func:`bench.markdown.name` is escaped as it is (its backticks stay backticks)."""
    out = []
    for piece, named in markdown.split_names(text):
        if named:
            out.append(html.escape(piece))
            continue
        parts = html.escape(piece).split("`")
        out.append("".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts)))
    return "".join(out)


def _bare(text: str) -> str:
    """``text`` without its :func:`bench.markdown.name` marks (for attributes and cells)."""
    return "".join(piece for piece, _ in markdown.split_names(text))


def render_html(doc: Document, title: str) -> str:
    """The whole page as one self-contained HTML string (figures embedded, no external reference)."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for kind, payload in doc.blocks:
        if kind.startswith("h"):
            out.append(f"<{kind}>{inline_html(payload)}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{inline_html(payload)}</p>")
        elif kind == "note":
            out.append(f'<p class="note">{inline_html(payload)}</p>')
        elif kind == "table":
            out.append(
                "<table><thead><tr>" + "".join(f"<th>{html.escape(_bare(h))}</th>" for h in payload.header)
            )
            out.append("</tr></thead><tbody>")
            for i, row in enumerate(payload.cells):
                tds = []
                for j, cell in enumerate(row):
                    cls = [
                        c for c, on in (("num", j in payload.numeric), ("best", (i, j) in payload.best)) if on
                    ]
                    attr = f' class="{" ".join(cls)}"' if cls else ""
                    tds.append(f"<td{attr}>{html.escape(_bare(cell))}</td>")
                out.append("<tr>" + "".join(tds) + "</tr>")
            out.append("</tbody></table>")
        elif kind == "figures":
            out.append('<div class="figs">')
            for f in payload:
                data = base64.b64encode(f.png).decode("ascii")
                cap = html.escape(_bare(f.title + (f". {f.caption}" if f.caption else "")))
                out.append(
                    f'<figure id="fig-{f.key}"><img alt="{html.escape(_bare(f.title))}" '
                    f'src="data:image/png;base64,{data}"><figcaption>{cap}</figcaption></figure>'
                )
            out.append("</div>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def render_markdown(doc: Document, title: str, figure_dir: str) -> str:
    """The page as Markdown, figures linked as ``<figure_dir>/<key>.png``."""
    out = [f"# {title}", ""]
    for kind, payload in doc.blocks:
        if kind.startswith("h"):
            out += ["#" * int(kind[1]) + " " + markdown.text(payload), ""]
        elif kind == "p":
            out += [markdown.text(payload), ""]
        elif kind == "note":
            out += [f"> **Note:** {markdown.text(payload)}", ""]
        elif kind == "table":
            out.append(
                markdown.table(payload.header, payload.cells, numeric=payload.numeric, bold=payload.best)
            )
        elif kind == "figures":
            for f in payload:
                alt = markdown.literal(_bare(f.title))
                out.append(f"![{alt}]({figure_dir}/{f.key}.png)")
                if f.caption:
                    out.append(f"*{markdown.text(f.caption)}*")
                out.append("")
    return "\n".join(out) + "\n"


def write_pages(out: Path, doc: Document, title: str, *, drop_stale_figures: bool = False) -> list[Path]:
    """Write ``out/figures/<key>.png``, ``out/report.html`` and ``out/report.md``.

    Parameters
    ----------
    drop_stale_figures : bool
        Remove PNGs in ``out/figures`` that this document does not draw (the comparison report
        owns its figures folder; the extract and sweep reports leave other files alone).

    Returns
    -------
    list of Path
        ``[report.html, report.md]``.
    """
    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    written = set()
    for f in doc.figures:
        fileio._write_bytes_atomic(fig_dir / f"{f.key}.png", f.png)
        written.add(f"{f.key}.png")
    if drop_stale_figures:
        for stale in fig_dir.glob("*.png"):
            if stale.name not in written:
                stale.unlink()
    return [
        fileio.write_text(out / "report.html", render_html(doc, title)),
        fileio.write_text(out / "report.md", render_markdown(doc, title, "figures")),
    ]

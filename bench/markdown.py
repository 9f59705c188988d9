"""The one Markdown table writer (GitHub pipe tables) behind every ``.md`` the bench writes:
scores, experiments, perf, the report.

Cells arrive as text (formatting numbers is the caller's business: digits differ per table).
A ``|`` in a cell is escaped so it cannot split the row, and ``&`` and ``<`` are escaped so a name
(a scene, an extractor) can never open an HTML tag or entity in a rendered page (``>`` alone opens
nothing and stays readable: "gross_errors (>1 px)").
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence


def text(value: object) -> str:
    """Running text (a heading, a paragraph, a caption) with ``&`` and ``<`` escaped."""
    return str(value).replace("&", "&amp;").replace("<", "&lt;")


def cell(value: object) -> str:
    """One cell's text, escaped for a pipe table."""
    return text(value).replace("|", "\\|").replace("\n", " ")


def table(
    header: Sequence[str],
    rows: Iterable[Sequence[object]],
    *,
    numeric: Collection[int] = (),
    bold: Collection[tuple[int, int]] = (),
) -> str:
    """A pipe table ending in a newline.

    Parameters
    ----------
    header : sequence of str
        Column titles.
    rows : iterable of sequences
        One sequence of cells per row, as many as the header.
    numeric : collection of int
        Indexes of right-aligned columns (numbers); the others are left-aligned.
    bold : collection of (row, column)
        Cells set in bold (e.g. the best value of a column); empty cells stay empty.
    """
    header = [cell(h) for h in header]
    lines = [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---:" if j in numeric else "---" for j in range(len(header))) + " |",
    ]
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"markdown.table: row {i} has {len(row)} cells, the header {len(header)}")
        cells = [cell(c) for c in row]
        cells = [f"**{c}**" if (i, j) in bold and c else c for j, c in enumerate(cells)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

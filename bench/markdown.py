"""The one Markdown table writer (GitHub pipe tables) behind every ``.md`` the bench writes:
scores, experiments, perf, the report.

Cells arrive as text (formatting numbers is the caller's business: digits differ per table).
A ``|`` in a cell is escaped so it cannot split the row, and ``&`` and ``<`` are escaped so a name
(a scene, an extractor) can never open an HTML tag or entity in a rendered page (``>`` alone opens
nothing and stays readable: "gross_errors (>1 px)").

Names are text, never Markdown: a cell is shown as written (``[``, ``]``, backticks, ``*`` and
``\\`` are backslash-escaped, and ``](`` cannot form a link), and running text marks each name it
quotes with :func:`name`, so a scene file called ``[x](javascript:alert(1)).py`` is no live link
and its backticks no code span, while the authored text around it keeps its `code` spans.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Iterable, Sequence

#: Control characters around a :func:`name` inside running text (no name or message holds them).
NAME_OPEN, NAME_CLOSE = "\x02", "\x03"
_NAMED = re.compile(f"{NAME_OPEN}(.*?){NAME_CLOSE}", re.DOTALL)
_MARKUP = re.compile(r"([\\`*\[\]])")


def name(value: object) -> str:
    """``value`` marked, inside running text, as a name to show literally (see :func:`split_names`)."""
    plain = str(value).replace(NAME_OPEN, "").replace(NAME_CLOSE, "")
    return f"{NAME_OPEN}{plain}{NAME_CLOSE}"


def split_names(value: object) -> list[tuple[str, bool]]:
    """Running text as (piece, is_name) pairs: authored text and the :func:`name` s it quotes."""
    pieces, at, s = [], 0, str(value)
    for m in _NAMED.finditer(s):
        pieces += [(s[at : m.start()], False), (m.group(1), True)]
        at = m.end()
    pieces.append((s[at:], False))
    return [(p, named) for p, named in pieces if p]


def literal(value: object) -> str:
    """A name as Markdown that shows it as written: no link, code span or emphasis."""
    escaped = _MARKUP.sub(r"\\\1", str(value)).replace("](", "]\\(")
    return escaped.replace("&", "&amp;").replace("<", "&lt;")


def text(value: object) -> str:
    """Running text (a heading, a paragraph, a caption) with ``&`` and ``<`` escaped and every
    :func:`name` in it shown literally."""
    return "".join(
        literal(p) if named else p.replace("&", "&amp;").replace("<", "&lt;")
        for p, named in split_names(value)
    )


def cell(value: object) -> str:
    """One cell's text, escaped for a pipe table: a cell is shown as written."""
    return (
        literal(str(value).replace(NAME_OPEN, "").replace(NAME_CLOSE, ""))
        .replace("|", "\\|")
        .replace("\n", " ")
    )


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

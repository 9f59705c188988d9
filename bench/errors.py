"""One family of user-input errors and one way to print them.

Every mistake a user can make (a bad option, a malformed scene, spec, calibration or image) is a
:class:`UserInputError` subclass raised where the mistake is found, with a message that names the
file, line or parameter. The CLI catches the base class once (``bench.cli.main``) and prints
:func:`one_line` of it with exit code 2; anything else is a bench bug (exit 1).

``UserInputError`` subclasses ``ValueError`` so code and tests that catch ``ValueError`` keep
working.
"""

from __future__ import annotations

import re

#: Exit code of a user mistake (Typer/Click use 2 for usage errors too).
USER_ERROR_EXIT = 2
#: Exit code of an internal error (a bench bug).
INTERNAL_ERROR_EXIT = 1
#: Exit code after Ctrl-C (128 + SIGINT), as shells report it.
INTERRUPTED_EXIT = 130


class UserInputError(ValueError):
    """A mistake in the user's input: printed as one line, exit code 2."""


def one_line(message: object) -> str:
    """``message`` on one line: Mitsuba's ``[file.cpp:123]`` tags and inlined tracebacks removed.

    Mitsuba errors span lines and a Python plugin's exception arrives with its traceback inlined;
    the user needs the content, joined with ``; ``.
    """
    text = re.sub(r"\[[\w./]+\.(cpp|h|py):\d+\]\s*", "", str(message))
    # Mitsuba indents continuation lines as "  - ..."; a leading "--option" is the message's own.
    parts = [re.sub(r"^-(?!-)\s*", "", p.strip()) for p in text.splitlines() if p.strip()]
    parts = [p for p in parts if not p.startswith(("Traceback (most recent call last)", 'File "'))]
    parts = [p.replace("Traceback (most recent call last):", "").strip() for p in parts]
    return "; ".join(p for p in parts if p and not p.startswith("^"))

"""The two ways tests run the ``laserbench`` command.

:func:`laserbench` starts a fresh ``python -m bench.cli`` process: for what the process boundary
decides (signals, the exit status of a real process, isolation, environment variables read at
start-up). :func:`laserbench_inprocess` runs the same error handling in this process through
typer's ``CliRunner``, for message and exit-code tests: about 0.1 s instead of 2 s per call.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import warnings

from tests.helpers.paths import ROOT

#: The program name ``python -m bench.cli`` reports in its usage errors.
_PROG_NAME = "python -m bench.cli"


def laserbench(*args, env=None, cwd=ROOT, timeout=600):
    """Run ``laserbench ARGS`` (``CI`` unset, so progress behaves as for a user); returns
    ``(returncode, stdout, stderr)``. ``env`` adds to this process's environment."""
    e = dict(os.environ)
    e.pop("CI", None)
    e.update(env or {})
    p = subprocess.run(
        [sys.executable, "-m", "bench.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=e,
        cwd=cwd,
    )
    return p.returncode, p.stdout, p.stderr


def laserbench_inprocess(*args, env=None, cwd=None):
    """Run ``laserbench ARGS`` in this process; returns ``(returncode, stdout, stderr)``.

    The same path as the ``laserbench`` script (:func:`bench.cli.main.run`: parsing, the commands'
    error handling, the one-line messages and exit codes) with stdout and stderr captured by
    typer's ``CliRunner``, ``CI`` unset, ``env`` added to the environment and ``cwd`` (default:
    the repository) the working folder for the call. Messages name the program as
    :func:`laserbench` does (``python -m bench.cli``), so both give the same stderr.
    """
    from typer.testing import CliRunner

    from bench.cli.main import run

    runner = CliRunner()
    overrides = {"CI": None, **{k: str(v) for k, v in (env or {}).items()}}
    with contextlib.ExitStack() as stack:
        stdout, stderr, _ = stack.enter_context(runner.isolation(env=overrides))
        stack.enter_context(contextlib.chdir(cwd or ROOT))
        # Warnings go to stderr as one line, as for a user (not recorded or raised by pytest).
        stack.enter_context(warnings.catch_warnings())
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        # The bench's log warnings reach a user's stderr through logging's last-resort handler;
        # under pytest its own handlers take them, so give the call a plain one on the captured stream.
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler.setLevel(logging.WARNING)
        logger = logging.getLogger("laserbench")
        logger.addHandler(handler)
        stack.callback(logger.removeHandler, handler)
        try:
            code = run([str(a) for a in args], prog_name=_PROG_NAME)
        except SystemExit as exc:  # a command that calls sys.exit itself
            code = exc.code if isinstance(exc.code, int) else 1
        sys.stdout.flush()
        sys.stderr.flush()
        out = stdout.getvalue().decode(runner.charset, "replace")
        err = stderr.getvalue().decode(runner.charset, "replace")
    return code, out, err


def _show_warning(message, category, filename, lineno, file=None, line=None):
    from bench.cli.main import one_line_warning

    sys.stderr.write(one_line_warning(message, category, filename, lineno, line))


def assert_clean_failure(rc, out, err, *words):
    """A user mistake: non-zero exit, no traceback, one stderr line naming every word."""
    assert rc != 0
    assert "Traceback" not in out + err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]

"""The one way tests run the ``laserbench`` command: a fresh ``python -m bench.cli`` process."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.helpers.paths import ROOT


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


def assert_clean_failure(rc, out, err, *words):
    """A user mistake: non-zero exit, no traceback, one stderr line naming every word."""
    assert rc != 0
    assert "Traceback" not in out + err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]

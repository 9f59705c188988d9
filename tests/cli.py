"""The one way tests run the ``laserbench`` command: a fresh ``python -m bench.cli`` process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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

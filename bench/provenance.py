"""Where and with what a result was made: package versions, the machine, the git commit.

Every result file that records its provenance (``meta.json`` of a frame, ``scores.json``, a sweep's
``sweep.json``, the perf and regression records, a report's footer) asks here, so the same fact
is spelled the same way everywhere.

:func:`versions` also feeds the render cache's key (through ``bench.pipeline.frames.frame``):
its keys and values must not change for an unchanged installation, or every cached frame misses.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path

#: Packages whose versions shape a rendered frame or a score (the render cache's key holds them).
CORE_PACKAGES = ("laserbench", "mitsuba", "drjit", "numpy", "trimesh")
#: The checkout this module lives in (``git_commit`` asks git there).
_CHECKOUT = Path(__file__).resolve().parents[1]


@functools.cache
def _version(name: str) -> str | None:
    # importlib.metadata scans site-packages (~1.6 ms per name); scans ask once per frame.
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def versions(*extra: str) -> dict[str, str | None]:
    """``{"python": "3.11.9", "laserbench": ..., "mitsuba": ..., ...}``: the Python version, then
    :data:`CORE_PACKAGES` and ``extra`` package names in order; None for a package not installed.

    Looked up once per process and name.
    """
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in (*CORE_PACKAGES, *extra):
        out[name] = _version(name)
    return out


def machine() -> dict:
    """Where a result was measured: ``node``, ``machine``, ``processor``, ``cpus``, ``system``."""
    return {
        "node": platform.node(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
    }


def git_commit() -> str | None:
    """Short commit of the checkout the bench runs from, or None outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=_CHECKOUT,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None

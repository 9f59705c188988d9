"""Plugins whose children leave the worker's process group (issue 25.15): each starts a sleeper
in a session of its own and writes its pid to ``$LASERBENCH_TEST_MARK``. Not in ``PLUGINS`` (the
shared runner would start sleepers in every probe): :func:`load` is their own loader."""

from __future__ import annotations

import os
import subprocess
import time

from extractors.base import Extractor, FunctionExtractor
from tests.hostile_plugins.good import centroid_rows


def _mark(pid: int) -> None:
    mark = os.environ.get("LASERBENCH_TEST_MARK")
    if mark:
        with open(mark, "a") as fh:
            fh.write(f"{pid}\n")


def new_session(image):
    """``subprocess.Popen(..., start_new_session=True)``: a sleeper in a new session."""
    _mark(subprocess.Popen(["sleep", "60"], start_new_session=True).pid)
    return centroid_rows(image)


def double_fork(image):
    """fork, setsid, fork: the grandchild is orphaned at once, in a session of its own."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.setsid()
        grandchild = os.fork()
        if grandchild == 0:
            os.close(write)  # the parent reads to end of file
            time.sleep(60)
            os._exit(0)
        os.write(write, f"{grandchild}\n".encode())
        os._exit(0)
    os.waitpid(pid, 0)
    os.close(write)
    with os.fdopen(read) as fh:
        _mark(int(fh.read()))
    return centroid_rows(image)


def load(name: str) -> Extractor:
    """``new_session`` or ``double_fork`` as an extractor (the runner's ``loader``)."""
    if name not in ("new_session", "double_fork"):
        raise ValueError(f"unknown fixture plugin {name!r}")
    return FunctionExtractor(globals()[name], name)

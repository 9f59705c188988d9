"""Expensive test inputs built once per test run, whichever pytest-xdist worker asks first.

A module-scoped fixture is built once per *worker*, and again each time a worker comes back to
the module: ``--dist worksteal`` hands a module's tests to both workers, in more than one run of
consecutive tests. What is built here lands in a folder every worker of the run shares, under
an exclusive lock, so a second caller (another worker, or the same one after a teardown) waits
for the first build and then reads it.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


def run_folder(tmp_path_factory) -> Path:
    """A folder of this test run that every xdist worker sees (created if needed).

    Under xdist each worker's base temp folder is ``<run>/popen-gwN``, so ``<run>`` is shared by
    the run's workers and by nothing else; without xdist the session's own base temp folder is.
    """
    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "shared"
    folder.mkdir(exist_ok=True)
    return folder


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if needed), waiting for any holder."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def build_once(tmp_path_factory, name: str, build: Callable[[Path], T]) -> T:
    """``build(folder)`` for an empty ``folder`` named ``name``, once per test run; every later
    call (any worker) gets the first call's return value (pickled) and the same folder.

    The folder is shared: tests must only read it (copy it before changing anything). A build
    that raised leaves no result, so the next caller builds again (and sees the same error).
    """
    shared = run_folder(tmp_path_factory)
    folder, done = shared / name, shared / f"{name}.pickle"
    with _locked(shared / f"{name}.lock"):
        if done.is_file():
            return pickle.loads(done.read_bytes())
        if folder.exists():
            shutil.rmtree(folder)  # left by a build that raised
        folder.mkdir()
        value = build(folder)
        done.write_bytes(pickle.dumps(value))
        return value

"""Worker: run hostile scene cases through ``laserbench render`` in-process (typer's CliRunner).

``python -m tests.stress.hostile_cli WORKDIR RESULTS.jsonl I,J,K...`` runs those cases of
:func:`tests.stress.hostile_scenes.all_cases` in order and appends one JSON line per case.
The line ``{"start": i}`` is written (and flushed) before case i runs, so when a case
kills the whole process (a native abort) the parent knows which one and restarts after it.
Writes to file descriptors 1 and 2 (Mitsuba's native log) are captured per case as well.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from tests.stress.hostile_scenes import OUTPUTS, all_cases


@contextlib.contextmanager
def captured_fds():
    """Redirect fds 1 and 2 to temporary files; yields a dict filled with their text on exit."""
    got = {}
    saved = [os.dup(1), os.dup(2)]
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.dup2(files[0].fileno(), 1)
        os.dup2(files[1].fileno(), 2)
        yield got
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
        for key, f in zip(("fd_out", "fd_err"), files, strict=True):
            f.seek(0)
            got[key] = f.read().decode("utf-8", "replace")
            f.close()


def args_for(case, path: Path, out: Path) -> list[str]:
    args = ["render", str(path), "--out", str(out)]
    if case.fast and case.suffix == ".xml":
        args += ["--spp", "1"]  # valid mutations render fast
    return args


def run_case(index: int, case, workdir: Path) -> dict:
    from typer.testing import CliRunner

    from bench.cli.main import app

    path = workdir / f"case{index:03d}{case.suffix}"
    path.write_bytes(case.content)
    out = workdir / f"out{index:03d}"
    t0 = time.perf_counter()
    with captured_fds() as fds:
        result = CliRunner().invoke(app, args_for(case, path, out))
    exc = result.exception
    return {
        "index": index,
        "id": case.id,
        "expect": case.expect,
        "needs_line": case.needs_line,
        "exit_code": result.exit_code,
        "stdout": result.stdout,
        "stderr": result.stderr,
        "exception": None if exc is None or isinstance(exc, SystemExit) else f"{type(exc).__name__}: {exc}",
        "outputs": sorted(p.name for p in out.iterdir()) if out.is_dir() else [],
        "seconds": time.perf_counter() - t0,
        **fds,
    }


def main(argv: list[str]) -> int:
    workdir, results = Path(argv[0]), Path(argv[1])
    indices = [int(v) for v in argv[2].split(",") if v]
    workdir.mkdir(parents=True, exist_ok=True)
    cases = all_cases()
    with results.open("a") as f:
        for i in indices:
            f.write(json.dumps({"start": i}) + "\n")
            f.flush()
            f.write(json.dumps(run_case(i, cases[i], workdir)) + "\n")
            f.flush()
    return 0


__all__ = ["OUTPUTS", "main", "run_case"]

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

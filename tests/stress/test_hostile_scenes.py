"""Hostile scene input: generated malformed scenes through ``laserbench render``.

Every malformed input must end with a non-zero exit, exactly one stderr line starting
``laserbench: error:``, no Python traceback (nor an exception escaping the CLI) and no output file
in ``--out``; XML parse errors keep the line number. Mutations that may still be valid scenes
(``expect="either"``) either render with every output present or fail that cleanly.

The bulk (``tests/stress/hostile_scenes.py``, ~280 cases) runs in-process through typer's
CliRunner inside a worker process (``tests/stress/hostile_cli.py``): a native crash (Dr.Jit abort,
SIGFPE) kills only the worker, which is restarted after the crashing case. The default run takes a
deterministic sample in-process and a few real ``python -m bench.cli`` subprocesses.

``KNOWN_BUGS`` lists inputs that currently break the rule, with the defect, in files this suite
does not own (reported to the lead); they are checked as strict xfails so that a fix is noticed.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.stress.hostile_scenes import OUTPUTS, all_cases

ROOT = Path(__file__).resolve().parents[2]
CASES = all_cases()
INDEX = {c.id: i for i, c in enumerate(CASES)}
#: Mitsuba's native log lines (e.g. a film warning before the error) go to stdout; not an error.
MITSUBA_LOG = re.compile(r"^(\x1b\[\d+m)*(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d (WARN|INFO|DEBUG) .*)?$")

KNOWN_BUGS: dict[str, str] = {}  # the two found (sys.exit at import, spp 0) are fixed


def run_worker(indices: list[int], workdir: Path, timeout: float = 900) -> dict[int, dict]:
    """Run cases (by index) in worker processes; a case that kills its worker is recorded as
    ``{"crashed": returncode}`` and the worker restarts after it."""
    results: dict[int, dict] = {}
    pending = sorted(indices)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("CI", None)
    log = workdir / "results.jsonl"
    while pending:
        log.unlink(missing_ok=True)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "tests.stress.hostile_cli",
                str(workdir),
                str(log),
                ",".join(map(str, pending)),
            ],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        started = None
        for line in log.read_text().splitlines() if log.exists() else []:
            rec = json.loads(line)
            if "start" in rec:
                started = rec["start"]
            else:
                results[rec["index"]] = rec
                started = None
        if proc.returncode != 0 and started is not None:
            results[started] = {"index": started, "id": CASES[started].id, "crashed": proc.returncode}
        elif proc.returncode != 0:
            raise AssertionError(f"worker failed outside a case: {proc.stderr[-2000:]}")
        pending = [i for i in pending if i not in results]
    return results


def problems(rec: dict) -> tuple[str, list[str]]:
    """('rendered' | 'failed' | 'crashed', what breaks the rule)."""
    if "crashed" in rec:
        return "crashed", [f"process died (return code {rec['crashed']})"]
    case = CASES[rec["index"]]
    found = []
    everything = rec["stdout"] + rec["stderr"] + rec["fd_out"] + rec["fd_err"]
    if "Traceback" in everything:
        found.append("a Python traceback was printed")
    if rec["exception"]:
        found.append(f"exception escaped the CLI: {rec['exception'][:200]}")
    stray = [
        line
        for line in (rec["stdout"] + rec["fd_out"]).splitlines()
        if line.strip() and not MITSUBA_LOG.match(line) and rec["exit_code"] != 0
    ]
    if stray:
        found.append(f"stdout: {stray[:3]}")
    if rec["exit_code"] == 0:
        if case.expect == "fail":
            found.append("a malformed scene rendered")
        missing = sorted(set(OUTPUTS) - set(rec["outputs"]))
        if missing:
            found.append(f"exit 0 but outputs missing: {missing}")
        return "rendered", found
    lines = [line for line in (rec["stderr"] + rec["fd_err"]).splitlines() if line.strip()]
    if len(lines) != 1 or not lines[0].startswith("laserbench: error: "):
        found.append(f"stderr is not one 'laserbench: error:' line: {lines[:4]}")
    partial = sorted(set(OUTPUTS) & set(rec["outputs"]))
    if partial:
        found.append(f"partial outputs left: {partial}")
    if case.needs_line and "line" not in rec["stderr"]:
        found.append(f"parse error without its line: {rec['stderr'].strip()[:200]}")
    return "failed", found


def summarise(results: dict[int, dict]) -> tuple[dict[str, int], dict[str, list[str]]]:
    counts = {"rendered": 0, "failed": 0, "crashed": 0}
    bad = {}
    for rec in results.values():
        kind, found = problems(rec)
        counts[kind] += 1
        if found:
            bad[rec["id"]] = found
    return counts, bad


def _report(bad: dict[str, list[str]]) -> str:
    return "\n".join(f"{k}: {'; '.join(v)}" for k, v in sorted(bad.items()))


@pytest.mark.stress
def test_every_hostile_input_fails_cleanly_or_renders(tmp_path):
    """All generated inputs; >= 200 must be malformed inputs that failed cleanly."""
    results = run_worker(list(range(len(CASES))), tmp_path)
    counts, bad = summarise(results)
    unexpected = {k: v for k, v in bad.items() if k not in KNOWN_BUGS}
    assert not unexpected, _report(unexpected)
    assert counts["failed"] - len(set(bad) & set(KNOWN_BUGS)) >= 200, counts
    for rec in results.values():
        if "crashed" not in rec and CASES[rec["index"]].expect == "fail":
            assert rec["exit_code"] != 0 or rec["id"] in KNOWN_BUGS, rec["id"]


#: Default-run sample: every 6th malformed case (all families, deterministic, none renders).
SAMPLE = [i for i, c in enumerate(CASES) if c.id not in KNOWN_BUGS and c.expect == "fail"][::6]


def test_hostile_sample_in_process(tmp_path):
    results = run_worker(SAMPLE, tmp_path)
    counts, bad = summarise(results)
    assert not bad, _report(bad)
    assert counts["failed"] == len(SAMPLE), counts


#: Real subprocesses (entry point, stderr as a user sees it): parse errors, wrong types, unknown
#: plugins, missing parts, binary garbage and a broken Python scene.
SUBPROCESS_SAMPLE = [
    next(c.id for c in CASES if c.id.startswith(prefix))
    for prefix in (
        "truncate@",
        "tag-lost-gt@",
        "tag-close-mismatch@",
        "garbage-random-",
        "wrong-type-",
        "wrong-unit-",
        "unknown-plugin-",
        "misspelt-",
        "missing-laser",
        "python-raises-at-import",
    )
]


@pytest.mark.parametrize("case_id", SUBPROCESS_SAMPLE)
def test_hostile_subprocess(tmp_path, case_id):
    case = CASES[INDEX[case_id]]
    path = tmp_path / f"scene{case.suffix}"
    path.write_bytes(case.content)
    out = tmp_path / "out"
    env = dict(os.environ)
    env.pop("CI", None)
    proc = subprocess.run(
        [sys.executable, "-m", "bench.cli", "render", str(path), "--out", str(out), "--spp", "1"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("laserbench: error: "), proc.stderr
    assert not [line for line in proc.stdout.splitlines() if line.strip() and not MITSUBA_LOG.match(line)]
    if case.needs_line:
        assert "line" in lines[0], lines[0]
    assert not out.exists() or not set(OUTPUTS) & {p.name for p in out.iterdir()}


@pytest.mark.parametrize(
    "case_id",
    [pytest.param(k, marks=pytest.mark.xfail(strict=True, reason=v)) for k, v in KNOWN_BUGS.items()],
)
def test_known_hostile_bugs(tmp_path, case_id):
    results = run_worker([INDEX[case_id]], tmp_path, timeout=120)
    kind, found = problems(results[INDEX[case_id]])
    assert not found, found

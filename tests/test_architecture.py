"""The layers of ``bench/`` hold: imports only go down, the model layer and ``extractors/`` never
import Mitsuba, and ``extractors/`` never reaches into the bench's rendering or pipeline.

Read from the source with ``ast`` (imports inside functions count too), so a violation fails here
before it is ever executed.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from tests.helpers.paths import ROOT

BENCH = ROOT / "bench"

#: Bottom to top. Modules at the package root (``bench/fileio.py``...) are the leaves.
LAYERS = ("<leaf>", "model", "metrics", "render", "pipeline", "harness", "reporting", "cli")
#: ``import bench`` registers the Mitsuba plugins when Mitsuba is imported (a hook, not a layer).
EXEMPT = {"bench/__init__.py"}
MITSUBA = ("mitsuba", "drjit")


def layer_of_module(name: str) -> str | None:
    """Layer of a dotted ``bench`` module name (None for names outside ``bench``)."""
    parts = name.split(".")
    if parts[0] != "bench":
        return None
    if len(parts) == 1:
        return "<leaf>"
    return parts[1] if parts[1] in LAYERS else "<leaf>"


def layer_of_file(path: Path) -> str:
    rel = path.relative_to(BENCH).parts
    return rel[0] if len(rel) > 1 else "<leaf>"


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in a file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return found


def upward_imports(files) -> list[str]:
    bad = []
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        if rel in EXEMPT:
            continue
        own = LAYERS.index(layer_of_file(path))
        for line, name in imports(path):
            target = layer_of_module(name)
            if name == "bench" or target is None:
                continue
            if name.count(".") == 1 and name.split(".")[1] in LAYERS:
                continue  # ``from bench import model`` names the package; its members are checked
            if LAYERS.index(target) > own:
                bad.append(f"{rel}:{line} imports {name} ({layer_of_file(path)} -> {target})")
    return bad


def test_every_module_of_bench_sits_in_a_layer_and_imports_only_downward():
    files = sorted(BENCH.rglob("*.py"))
    assert len(files) > 30
    assert {layer_of_file(p) for p in files} <= set(LAYERS)
    assert upward_imports(files) == []


def test_the_model_layer_and_extractors_never_import_mitsuba():
    files = sorted((BENCH / "model").rglob("*.py")) + sorted((ROOT / "extractors").rglob("*.py"))
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {name}"
        for p in files
        for line, name in imports(p)
        if name.split(".")[0] in MITSUBA
    ]
    assert bad == []


def test_extractors_never_import_the_bench_above_its_leaves():
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {name}"
        for p in sorted((ROOT / "extractors").rglob("*.py"))
        for line, name in imports(p)
        if layer_of_module(name) not in (None, "<leaf>")
    ]
    assert bad == []


@pytest.mark.parametrize(
    "source, importing, expected",
    [
        ("bench/pipeline/jobs/scan.py", "bench.reporting.figures", ["pipeline -> reporting"]),
        ("bench/model/sensor.py", "bench.render.scene", ["model -> render"]),
        ("bench/reporting/report.py", "bench.metrics.score", []),
    ],
)
def test_the_checker_catches_an_upward_import(tmp_path, monkeypatch, source, importing, expected):
    """The check can fail: a planted upward import is reported, a downward one is not."""
    fake_bench = tmp_path / "bench"
    target = fake_bench / source.split("/", 1)[1]
    target.parent.mkdir(parents=True)
    module, _, member = importing.rpartition(".")
    target.write_text(f"def f():\n    from {module} import {member}\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "BENCH", fake_bench)
    found = upward_imports([target])
    assert [b.split("(")[1].rstrip(")") for b in found] == expected


def test_the_reporting_layer_never_runs_an_extractor():
    """Reporting reads results (rows.csv, scores): it imports neither the runner nor extractor code."""
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {name}"
        for p in sorted((BENCH / "reporting").rglob("*.py"))
        for line, name in imports(p)
        if name.startswith("bench.pipeline.isolation.runner") or name.split(".")[0] == "extractors"
    ]
    assert bad == []

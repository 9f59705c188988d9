"""The docs cannot drift from the code: every module of ``bench/`` is named in
docs/architecture.md, every CLI command has a section in docs/, every relative link resolves and
every repository path a page names exists. Each check is also shown to fail on a planted gap."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.helpers.paths import ROOT

DOCS = ROOT / "docs"
ARCHITECTURE = DOCS / "architecture.md"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


# ----------------------------------------------------------------------------------- modules


def bench_modules(root: Path = ROOT) -> list[Path]:
    """Every module under bench/ but the package ``__init__`` files (as the acceptance check)."""
    return sorted(
        p for p in (root / "bench").rglob("*.py") if "__pycache__" not in p.parts and p.name != "__init__.py"
    )


def unnamed_modules(text: str, modules: list[Path]) -> list[str]:
    """Modules whose stem does not appear in ``text`` as inline code (`` `stem` ``)."""
    return [str(p.relative_to(ROOT)) for p in modules if f"`{p.stem}`" not in text]


def test_every_bench_module_is_named_in_the_architecture_page():
    missing = unnamed_modules(ARCHITECTURE.read_text(encoding="utf-8"), bench_modules())
    assert not missing, f"docs/architecture.md does not name {missing}: add a row to its module table"


def test_the_module_check_reports_a_missing_module():
    text = ARCHITECTURE.read_text(encoding="utf-8")
    modules = bench_modules()
    assert len(modules) > 50  # the walk found the package, not an empty folder
    victim = next(p for p in modules if p.stem == "rangeimage")
    before = set(unnamed_modules(text, modules))
    after = set(unnamed_modules(text.replace("`rangeimage`", "rangeimage"), modules))
    assert after - before == {str(victim.relative_to(ROOT))}


def stale_rows(text: str, modules: list[Path]) -> list[str]:
    """Module-table rows (``| `stem` | role |`` under "Every module") naming no module or
    package of bench/ any more."""
    section = text.split("## Every module", 1)[-1].split("\n## ", 1)[0]
    known = {p.stem for p in modules} | {p.parent.name for p in modules}
    return [stem for stem in re.findall(r"^\| `([\w]+)` \|", section, re.M) if stem not in known]


def test_the_architecture_page_names_no_module_that_is_gone():
    stale = stale_rows(ARCHITECTURE.read_text(encoding="utf-8"), bench_modules())
    assert not stale, f"docs/architecture.md has rows for modules that no longer exist: {stale}"
    assert stale_rows("## Every module\n| `statistics` | gone |\n", bench_modules()) == ["statistics"]


# ---------------------------------------------------------------------------------- commands


def cli_command():
    """The ``laserbench`` Click command, built from the Typer app the entry point runs."""
    import typer

    from bench.cli.main import build_app

    return typer.main.get_command(build_app())


def command_paths(command, prefix: str = "laserbench") -> list[str]:
    """``laserbench``, ``laserbench run``, ``laserbench perf compare``, ...: every command and
    sub-command, depth first."""
    out = [prefix]
    for name, sub in sorted(getattr(command, "commands", {}).items()):
        if not getattr(sub, "hidden", False):
            out += command_paths(sub, f"{prefix} {name}")
    return out


_HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)
_COMMAND_WORDS = re.compile(r"^laserbench((?:\s+[a-z][a-z0-9_-]*)*)")


def documented_commands(texts: list[str]) -> set[str]:
    """Commands that head a Markdown section: ``## `laserbench perf compare` OLD NEW`` documents
    ``laserbench perf compare`` (the command words up to the first argument or punctuation)."""
    found = set()
    for text in texts:
        for heading in _HEADING.findall(re.sub(r"```.*?```", "", text, flags=re.S)):
            m = _COMMAND_WORDS.match(heading.replace("`", "").strip())
            if m:
                found.add(" ".join(["laserbench", *m.group(1).split()]))
    return found


def _doc_texts() -> list[str]:
    return [p.read_text(encoding="utf-8") for p in sorted(DOCS.glob("*.md"))]


def test_every_cli_command_has_a_section_in_the_docs():
    paths = command_paths(cli_command())
    missing = sorted(set(paths[1:]) - documented_commands(_doc_texts()))
    assert not missing, f"no docs/ section (heading) for {missing}: add one to docs/cli.md"


def test_the_command_check_reports_a_missing_section():
    paths = command_paths(cli_command())
    assert {"laserbench run", "laserbench perf compare", "laserbench regression check"} <= set(paths)
    texts = [t.replace("## `laserbench scan`", "## Scanning") for t in _doc_texts()]
    assert "laserbench scan" not in documented_commands(texts)
    # A heading for a deeper command does not stand in for its group, nor the group for it.
    assert documented_commands(["### `laserbench perf compare` OLD NEW"]) == {"laserbench perf compare"}
    assert documented_commands(["```\n## laserbench run\n```"]) == set()


# ------------------------------------------------------------------------------------- links

_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def anchors(text: str) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces to hyphens."""
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in _HEADING.findall(prose)}


def broken_links(page: Path, text: str) -> list[str]:
    """Relative link targets of a Markdown page (code blocks and spans left out) that name no
    existing file or folder, or no heading of the Markdown page they point into."""
    prose = re.sub(r"`[^`\n]*`", "", re.sub(r"```.*?```", "", text, flags=re.S))
    out = []
    for target in _LINK.findall(prose):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):
            continue  # http(s)://, mailto:
        path, _, fragment = target.partition("#")
        file = page.parent / path if path else page
        if not file.exists():
            out.append(f"{page.relative_to(ROOT)}: {target}")
        elif fragment and file.suffix == ".md":
            heads = anchors(text if file == page else file.read_text(encoding="utf-8"))
            if fragment not in heads:
                out.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_files_that_exist(page):
    broken = broken_links(page, page.read_text(encoding="utf-8"))
    assert not broken, broken


def test_the_link_check_reports_a_broken_link():
    page = DOCS / "formats.md"
    text = (
        "[ok](extract.md#holes) [gone](no_such_page.md) [web](https://example.org) `[c](x.md)`"
        " [stale](cli.md#laserbench-frobnicate) [here](#conventions)\n# Conventions\n"
    )
    assert broken_links(page, text) == [
        "docs/formats.md: no_such_page.md",
        "docs/formats.md: cli.md#laserbench-frobnicate (no such heading)",
    ]


def test_the_readme_links_every_docs_page():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    unlinked = [p.name for p in DOCS.glob("*.md") if f"](docs/{p.name})" not in readme]
    assert not unlinked, f"README.md does not link {unlinked}"


# ------------------------------------------------------------------------------------- paths

#: Inline-code paths into the repository that a page may name (`bench/metrics/rows.py`).
_REPO_PATH = re.compile(r"`((?:bench|extractors|scenes|tests|tools|results|examples|docs)/[\w./-]*)`")


def missing_paths(text: str) -> list[str]:
    """Repository paths named in inline code that do not exist (globs and placeholders skipped)."""
    return sorted(
        {p for p in _REPO_PATH.findall(text) if not re.search(r"[*<>]", p) and not (ROOT / p).exists()}
    )


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_path_a_page_names_exists(page):
    missing = missing_paths(page.read_text(encoding="utf-8"))
    assert not missing, f"{page.relative_to(ROOT)} names paths that do not exist: {missing}"


def test_the_path_check_reports_a_moved_module():
    assert missing_paths("`bench/metrics/rows.py` and `bench/pipeline/statistics.py`") == [
        "bench/pipeline/statistics.py"
    ]

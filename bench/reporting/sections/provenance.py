"""The provenance section: per scene the hash, seed, spp, variant, frame, commit, machine and
package versions; the scan's and perf's own records; and what built the report."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from bench.provenance import git_commit, versions
from bench.reporting.document import Document, Table, plain
from bench.reporting.results import ReportError, SceneResults, read_json
from bench.reporting.sections.scan import scan_dirs

__all__ = ["provenance_section"]


def provenance_section(doc: Document, scenes: Sequence[SceneResults], results_dir: Path) -> None:
    import matplotlib

    doc.heading(2, "Provenance")
    fields = [
        ("scene hash", lambda s: s.provenance.get("scene_hash", s.meta.get("scene_hash"))),
        ("kind", lambda s: s.meta.get("kind")),
        ("seed", lambda s: s.provenance.get("seed", s.meta.get("seed"))),
        ("spp", lambda s: s.provenance.get("spp", s.meta.get("spp"))),
        ("variant", lambda s: s.provenance.get("variant", s.meta.get("variant"))),
        ("frame", lambda s: f"{s.image.shape[1]} x {s.image.shape[0]} px, {s.meta.get('bits', '?')} bit"),
        ("render (s)", lambda s: (s.meta.get("timings_s") or {}).get("render")),
        ("commit (scores)", lambda s: s.provenance.get("commit")),
        ("machine", lambda s: s.provenance.get("machine")),
    ]
    keys = sorted({k for s in scenes for k in (s.provenance.get("versions") or s.meta.get("versions") or {})})
    for k in keys:
        fields.append(
            (k, lambda s, k=k: (s.provenance.get("versions") or s.meta.get("versions") or {}).get(k))
        )
    cells = [[label] + [plain(get(s)) for s in scenes] for label, get in fields]
    doc.table(Table(["field"] + [s.name for s in scenes], cells))
    for folder in scan_dirs(results_dir):
        p = folder / "scan_scores.json"
        try:
            data = read_json(p) if p.is_file() else None
        except ReportError:
            data = None  # already noted in the scan section
        if isinstance(data, dict):
            keys = ("scene", "scene_hash", "extractor", "frames", "step_mm", "versions")
            info = {k: data[k] for k in keys if k in data}
            doc.text(
                f"`{p.relative_to(results_dir).as_posix()}`: "
                + "; ".join(f"{k}: {plain(v)}" for k, v in info.items())
            )
    for extra in ("perf/perf.json",):
        p = results_dir / extra
        if p.is_file():
            try:
                data = read_json(p)
            except ReportError:
                data = None  # already noted in its own section
            if isinstance(data, dict):
                info = {k: data[k] for k in ("machine", "versions", "commit", "device") if k in data}
                if info:
                    doc.text(f"`{extra}`: " + "; ".join(f"{k}: {plain(v)}" for k, v in info.items()))
    here = versions()
    doc.text(
        f"Report built by laserbench {here.get('laserbench')} (commit {git_commit() or 'unknown'}), "
        f"matplotlib {matplotlib.__version__}, numpy {here.get('numpy')}, Python {here.get('python')}; "
        + rows_source(scenes)
        + "."
    )


def rows_source(scenes: Sequence[SceneResults]) -> str:
    """Where the per-column figures' rows came from: the report reads each scene's ``rows.csv``
    (written by ``laserbench run``) and never runs an extractor, so a scene without one has none."""
    text = (
        "per-column rows read from each scene's rows.csv as `laserbench run` wrote them (no extractor re-run)"
    )
    missing = [s.name for s in scenes if not (s.folder / "rows.csv").is_file()]
    if missing:
        text += f"; no rows.csv in {', '.join(missing)}: per-column figures left out there"
    return text

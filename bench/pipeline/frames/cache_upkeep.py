"""What the cache folder holds and how to shrink it: ``laserbench cache info|prune``.

Entries (:func:`entries`): each rendered frame (a ``KEY/`` folder of
:mod:`bench.pipeline.frames.render_cache`), each memoised extractor result
(``results/KEY.npz``, :mod:`bench.pipeline.isolation.result_cache`) and each file of the cache's
other folders (interreflection probes, converted meshes). An entry's age is that of its newest
file (entries are written once, never updated in place). Unfinished entries (``*.tmp-*``, hidden
names) are never listed, so :func:`prune` never removes a half-written entry; they are the
writers' own upkeep (``cache_folder.sweep_abandoned``).

A concurrent run: an entry written in the last :data:`IN_USE_S` seconds is skipped (its writer
may still be using it), and a frame entry is renamed aside in one ``os.replace`` before it is
deleted, so a reader sees the whole entry or a miss (which it re-renders), never part of one.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import time
from pathlib import Path

from bench.pipeline.frames.cache_folder import cache_dir

__all__ = ["IN_USE_S", "Entry", "entries", "prune"]

#: Entries younger than this (s) may belong to a running writer: prune leaves them.
IN_USE_S = 60.0
_KEY_RE = re.compile(r"^[0-9a-f]{64}$")


@dataclasses.dataclass(frozen=True)
class Entry:
    """One cache entry: ``kind`` (``frame``, ``result`` or the folder name), its path, its size
    in bytes and its mtime (s since the epoch, the newest of its files)."""

    kind: str
    path: Path
    bytes: int
    mtime: float


def _unfinished(name: str) -> bool:
    return name.startswith(".") or ".tmp-" in name or name.endswith(".tmp")


def _folder_entry(path: Path) -> Entry | None:
    size, newest = 0, 0.0
    try:
        for f in path.iterdir():
            st = f.lstat()
            size += st.st_size
            newest = max(newest, st.st_mtime)
        newest = newest or path.lstat().st_mtime
    except OSError:  # removed meanwhile, or unreadable: not ours to count
        return None
    return Entry("frame", path, size, newest)


def entries(root: str | os.PathLike | None = None) -> list[Entry]:
    """Every finished entry under the cache folder ``root`` (default :func:`cache_dir`), oldest first."""
    base = cache_dir(root)
    found: list[Entry] = []
    if not base.is_dir():
        return found
    for child in base.iterdir():
        if _unfinished(child.name) or child.is_symlink():
            continue
        if child.is_dir() and _KEY_RE.match(child.name):
            entry = _folder_entry(child)
            if entry is not None:
                found.append(entry)
        elif child.is_dir():
            kind = "result" if child.name == "results" else child.name
            for f in child.rglob("*"):
                if _unfinished(f.name) or not f.is_file() or f.is_symlink():
                    continue
                try:
                    st = f.stat()
                except OSError:
                    continue
                found.append(Entry(kind, f, st.st_size, st.st_mtime))
    return sorted(found, key=lambda e: (e.mtime, str(e.path)))


def _remove(entry: Entry) -> bool:
    """Delete one entry (a frame folder renamed aside first); False when it went meanwhile."""
    try:
        if entry.kind == "frame":
            aside = entry.path.with_name(f".{entry.path.name}.prune-{os.getpid()}")
            os.replace(entry.path, aside)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            entry.path.unlink()
    except FileNotFoundError:
        return False
    return True


def prune(
    root: str | os.PathLike | None = None,
    *,
    older_than_s: float | None = None,
    max_bytes: float | None = None,
    now: float | None = None,
) -> tuple[list[Entry], list[Entry]]:
    """Remove the entries older than ``older_than_s``, then the oldest until the cache holds at
    most ``max_bytes``; entries of the last :data:`IN_USE_S` seconds are kept.

    Returns (removed, kept) entries.
    """
    now = time.time() if now is None else now
    listed = entries(root)
    removed: list[Entry] = []
    kept: list[Entry] = []
    total = sum(e.bytes for e in listed)
    for e in listed:  # oldest first
        in_use = now - e.mtime < IN_USE_S
        too_old = older_than_s is not None and now - e.mtime > older_than_s
        too_big = max_bytes is not None and total > max_bytes
        if not in_use and (too_old or too_big) and _remove(e):
            removed.append(e)
            total -= e.bytes
        else:
            kept.append(e)
    return removed, kept

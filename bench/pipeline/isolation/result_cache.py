"""Memoised extractor results: an unchanged extractor on an unchanged frame is not run again.

Together with the render cache this makes a re-run of the main job after adding or changing one
extractor cost only that extractor: the others' rows come from here, keyed by the frame's cache
key (which covers the scene's inputs), the extractor's name, its parameters and a hash of its code:
for a built-in, its own module and the modules of the ``extractors`` package it imports,
transitively (read from the source with ``ast``, so editing ``cog.py`` re-runs ``cog`` and what
builds on it, not every built-in); for a plugin, every file of its distribution
(:func:`distribution_digest`). Imports no plugin code. The timing stored with the rows is the one
measured when they were computed.

Faults: any damaged entry (truncated, garbage, a folder or a symlink loop in its place, the
``results`` folder replaced by a file) is a miss and is rewritten; an unwritable cache is one
warning and the run goes on (``bench.pipeline.frames.render_cache.store_or_warn``'s rule).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

FORMAT = 1


def _imported_names(tree: ast.AST, package: str) -> set[str]:
    """Absolute module names an AST imports (relative imports resolved against ``package``)."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def builtin_closure(module: str) -> list[Path]:
    """Source files of ``module`` (e.g. ``extractors.cog``) and of every module of the
    ``extractors`` package it imports, transitively, package ``__init__`` included. Sorted."""
    root = Path(importlib.util.find_spec("extractors").origin).parent
    todo, seen, files = [module, "extractors"], set(), set()
    while todo:
        name = todo.pop()
        if name in seen or not (name == "extractors" or name.startswith("extractors.")):
            continue
        seen.add(name)
        rel = name.split(".")[1:]
        path = root.joinpath(*rel).with_suffix(".py") if rel else root / "__init__.py"
        if not path.is_file():
            continue  # a name imported from a module, not a module
        files.add(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        todo.extend(_module_imports(path, package))
    return sorted(files)


#: (path, package) -> (mtime_ns, size, imported names) of module files already parsed.
_imports: dict[tuple[str, str], tuple[int, int, frozenset]] = {}


def _module_imports(path: Path, package: str) -> frozenset:
    """:func:`_imported_names` of one module file, memoised while its mtime and size hold (a sweep
    keys every cell by its extractors' code: parsing their modules again each time was ~25 ms a
    cell and extractor)."""
    return _while_unchanged(
        _imports,
        (str(path), package),
        path.stat(),
        lambda: frozenset(_imported_names(ast.parse(path.read_bytes()), package)),
    )


def _while_unchanged(memo: dict, key, st: os.stat_result, compute):
    """``compute()`` of a file whose stat is ``st``, memoised in ``memo[key]`` while its mtime
    and size hold. Only a file unchanged for 2 s is memoised: two edits within one timestamp tick
    (same size, same mtime) must not look alike ("racy" entries, as git calls them)."""
    found = memo.get(key)
    if found is not None and found[:2] == (st.st_mtime_ns, st.st_size):
        return found[2]
    value = compute()
    if time.time_ns() - st.st_mtime_ns > 2_000_000_000:
        memo[key] = (st.st_mtime_ns, st.st_size, value)
    return value


def extractor_code_hash(name: str) -> str | None:
    """Hash of the code behind an installed extractor, without importing it (None if unknown)."""
    from extractors import registry

    try:
        base, _ = registry.parse_spec(name)  # a spec's parameters are part of its name (the key)
    except registry.UnknownExtractorError:
        return None
    if registry.is_file_spec(base):
        return registry.file_spec_digest(base)
    info = registry.available().get(base)
    if info is None:
        return None
    module = info.value.split(":", 1)[0]
    h = hashlib.sha256(f"{info.value}|{info.dist}".encode())
    try:
        if info.builtin:
            files = builtin_closure(module)
        else:
            spec = importlib.util.find_spec(module)
            files = [Path(spec.origin)] if spec and spec.origin else []
            # The plugin's whole distribution: a module its entry point imports counts too.
            h.update((distribution_digest(info.dist) or "").encode())
    except (ImportError, ValueError, AttributeError):
        return None
    if not files:
        return None
    for path in files:
        h.update(path.read_bytes())
    return h.hexdigest()


#: Folders never hashed as part of an editable plugin's source tree.
_SKIP_DIRS = {"__pycache__", ".git", ".hg", ".venv", "venv", "build", "dist", "node_modules", ".tox"}


def _editable_root(dist: importlib.metadata.Distribution) -> Path | None:
    """Source folder of an editable (``pip install -e``) installation, else None."""
    try:
        info = json.loads(dist.read_text("direct_url.json") or "{}")
    except ValueError:
        return None
    if not info.get("dir_info", {}).get("editable") or not str(info.get("url", "")).startswith("file://"):
        return None
    from urllib.parse import unquote, urlparse

    root = Path(unquote(urlparse(info["url"]).path))
    return root if root.is_dir() else None


def _source_files(root: Path) -> list[Path]:
    """Regular files under ``root`` that make up a package's source (no caches, VCS, builds)."""
    found = []
    for folder, dirs, names in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d not in _SKIP_DIRS and not d.endswith(".egg-info"))
        found += [Path(folder) / n for n in sorted(names) if not n.endswith((".pyc", ".pyo"))]
    return found


def distribution_digest(dist_name: str) -> str | None:
    """sha256 over every file of an installed distribution: its name and bytes, file by file.

    The files are those its RECORD (``Distribution.files``) lists, compiled ``.pyc`` aside; for an
    editable installation, whose RECORD lists only a link to the source, every file under its
    source folder. So a change to any module of a plugin, not only its entry module or version,
    changes the digest. None when no such distribution is installed.
    """
    if not dist_name:
        return None
    try:
        dist = importlib.metadata.distribution(dist_name)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return None
    h = hashlib.sha256(f"{dist.metadata['Name']}|{dist.version}".encode())
    editable = _editable_root(dist)
    if editable is not None:
        entries = [(p.relative_to(editable).as_posix(), p) for p in _source_files(editable)]
    else:
        entries = [
            (str(f), Path(dist.locate_file(f)))
            for f in (dist.files or [])
            if not str(f).endswith((".pyc", ".pyo"))
        ]
    for name, path in sorted(entries, key=lambda e: e[0]):
        h.update(name.encode() + b"\0" + _file_digest(path))
    return h.hexdigest()


#: path -> (mtime_ns, size, sha256): a distribution's files are hashed again only when they change
#: (result keys are asked for once per extractor and scene).
_digests: dict[str, tuple[int, int, bytes]] = {}


def _file_digest(path: Path) -> bytes:
    try:
        st = path.stat()
        if not path.is_file():
            return b"not a file"
        return _while_unchanged(_digests, str(path), st, lambda: hashlib.sha256(path.read_bytes()).digest())
    except FileNotFoundError:
        return b"missing"
    except OSError:
        return b"unreadable"


def result_key(frame_key: str, name: str, params: dict | None = None) -> str | None:
    code = extractor_code_hash(name)
    if code is None or frame_key is None:
        return None
    blob = json.dumps(
        {"f": FORMAT, "frame": frame_key, "name": name, "code": code, "params": params or {}}, sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def _path(root: Path, key: str) -> Path:
    return Path(root) / "results" / f"{key}.npz"


#: Largest result entry read, bytes (rows, peak, width of one frame: ~100 kB for 4096 columns).
MAX_ENTRY_BYTES = 64 * 2**20


def _readable_entry(path: Path) -> bool:
    """A regular file of plausible size (a link to /dev/zero or a huge sparse file is damage)."""
    import stat

    try:
        st = os.stat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_size <= MAX_ENTRY_BYTES


def load(root, key: str | None):
    """(status, rows (W,) float64 or None, ms_per_frame) or None on a miss or a damaged entry."""
    if key is None:
        return None
    path = _path(root, key)
    if not _readable_entry(path):
        return None  # missing or damaged: a miss, rewritten by the next store
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format"]) != FORMAT or str(z["key"]) != key:
                return None
            rows = z["rows"].astype(np.float64) if z["rows"].size else None
            return str(z["status"]), rows, float(z["ms"])
    except (OSError, KeyError, ValueError, EOFError, Exception):  # any damage is a miss
        return None


def load_line(root, key: str | None):
    """The memoised ``LineResult`` (rows, peak, width, saturated; (W,) each) or None when the entry
    is missing, damaged or was stored with rows only."""
    if key is None:
        return None
    from extractors.base import LineResult

    if not _readable_entry(_path(root, key)):
        return None
    try:
        with np.load(_path(root, key), allow_pickle=False) as z:
            if str(z["key"]) != key or "peak" not in z.files:
                return None
            width = z["width"].astype(np.float64) if z["width"].size else None
            return LineResult(
                rows=z["rows"].astype(np.float64),
                peak=z["peak"].astype(np.float64),
                width=width,
                saturated=z["saturated"].astype(bool),
            )
    except Exception:  # any damage is a miss
        return None


def store(root, key: str | None, status: str, rows, ms: float, result=None) -> None:
    """Store an outcome (only successful ones are worth keeping; failures re-run next time).

    ``result`` (the ``LineResult``, optional) keeps peak, width and saturation too, for ``rows.csv``.
    Whatever is in the entry's place (a damaged file, a folder, a symlink) is replaced; a cache
    that cannot be written is one warning, never an error.
    """
    if key is None or status != "ok":
        return
    from bench.pipeline.frames import render_cache as cache

    extra = {}
    if result is not None:
        extra = {
            "peak": np.asarray(result.peak, dtype=np.float64),
            "width": np.asarray([] if result.width is None else result.width, dtype=np.float64),
            "saturated": np.asarray(result.saturated, dtype=bool),
        }
    try:
        folder = cache.own_dir(root, "results")
        cache.sweep_abandoned(root)
        path = _path(root, key)
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)  # a folder where the entry belongs: damage
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{key}.tmp-{cache.writer_tag()}-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(
                    f,
                    format=FORMAT,
                    key=key,
                    status=status,
                    rows=np.asarray(rows, dtype=np.float64),
                    ms=ms,
                    **extra,
                )
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError as exc:
        cache.warn_unusable(root, exc)

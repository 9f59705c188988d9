"""The cache folder and its upkeep, shared by every cache of the bench: rendered frames
(:mod:`bench.pipeline.frames.render_cache`), memoised extractor results
(:mod:`bench.pipeline.isolation.result_cache`) and interreflection probes.

Directory: an explicit folder (the CLI's ``--cache DIR``), else ``$LASERBENCH_CACHE``, else
``$XDG_CACHE_HOME/laserbench``, else ``~/.cache/laserbench`` (:func:`cache_dir`).

Upkeep: damage is discarded and rewritten: a file or link where one of the cache's own folders
should be is removed (:func:`own_dir`). Temporary names carry their writer's ``HOST.PID``
(:func:`writer_tag`), so unfinished entries and result files of writers that no longer run
(killed scans) are removed the first time a process stores into the cache
(:func:`sweep_abandoned`). An unusable cache is said once per process and folder
(:func:`warn_unusable`); the caller goes on without it.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import socket
import time
from pathlib import Path

from bench import settings

__all__ = ["ENV_VAR", "STALE_TMP_S", "cache_dir", "own_dir", "sweep_abandoned", "warn_unusable", "writer_tag"]

ENV_VAR = settings.CACHE
#: Unfinished entries of crashed writers older than this are swept (any host's).
STALE_TMP_S = 3600.0

_log = logging.getLogger("laserbench.cache")


def cache_dir(explicit: str | os.PathLike | None = None) -> Path:
    """The cache directory (not created here).

    Parameters
    ----------
    explicit : str or PathLike, optional
        Wins when given (the CLI's ``--cache DIR``); ``~`` is expanded.

    Returns
    -------
    Path
        ``explicit``, else ``$LASERBENCH_CACHE``, else ``$XDG_CACHE_HOME/laserbench`` (an
        absolute XDG path only, as the XDG spec asks), else ``~/.cache/laserbench``.
    """
    if explicit is not None:
        if str(explicit) == "":
            raise ValueError("cache_dir: explicit must be a directory path, got ''")
        return Path(explicit).expanduser()
    return settings.default_cache_dir()


def writer_tag() -> str:
    """``HOST.PID`` of this process, put into temporary names so a later run can tell an
    abandoned one (its writer is gone) from one being written right now."""
    host = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40] or "host"
    return f"{host}.{os.getpid()}"


_TMP_RE = re.compile(r"\.tmp-(?P<host>\w+)\.(?P<pid>\d+)-")


def _abandoned(name: str, mtime: float, now: float) -> bool:
    """True for a temporary name whose writer no longer runs on this host, or older than
    STALE_TMP_S (a writer on another host, or a name without a writer tag)."""
    if now - mtime > STALE_TMP_S:
        return True
    match = _TMP_RE.search(name)
    if match is None or match["host"] != writer_tag().rsplit(".", 1)[0]:
        return False
    pid = int(match["pid"])
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # alive, another user's
    return False


_swept: set[str] = set()


def sweep_abandoned(root: str | os.PathLike | None = None) -> int:
    """Remove, once per process and cache folder, the temporary entries and result files of
    writers that no longer run (a scan or run killed mid-write). Returns how many went."""
    directory = cache_dir(root)
    if str(directory) in _swept:
        return 0
    _swept.add(str(directory))
    now = time.time()
    removed = 0
    for folder in (directory, directory / "results", directory / "probes"):
        try:
            names = list(os.scandir(folder))
        except OSError:
            continue
        for item in names:
            if ".tmp" not in item.name and ".bad-" not in item.name:
                continue
            try:
                if not _abandoned(item.name, item.stat(follow_symlinks=False).st_mtime, now):
                    continue
                if item.is_dir(follow_symlinks=False):
                    shutil.rmtree(item.path)
                else:
                    os.unlink(item.path)
                removed += 1
            except OSError:
                pass  # gone already, or not ours to remove
    return removed


def own_dir(root: str | os.PathLike | None, name: str) -> Path:
    """The cache's sub-folder ``name`` (``results``, ``probes``), created if needed.

    A file or symlink where it should be is damage and is removed first. The cache root itself is
    the user's path and is never removed: when it is not a usable folder, the OSError propagates
    (callers warn once and go on uncached).
    """
    directory = cache_dir(root)
    directory.mkdir(parents=True, exist_ok=True)
    sub = directory / name
    if sub.is_symlink() or (sub.exists() and not sub.is_dir()):
        _log.warning("cache: replaced damaged folder %s (it was not a folder)", sub)
        sub.unlink()
    sub.mkdir(exist_ok=True)
    return sub


_warned: set[str] = set()


def warn_unusable(root: str | os.PathLike | None, exc: OSError) -> None:
    """Say once per process and cache folder that the cache cannot be written; the caller goes
    on without it (an unusable cache costs speed, not results)."""
    directory = str(cache_dir(root))
    if directory in _warned:
        return
    _warned.add(directory)
    reason = exc.strerror or str(exc) or type(exc).__name__
    where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
    _log.warning(
        "laserbench: warning: cache %s is not writable: %s%s; going on without it", directory, reason, where
    )

"""Every ``LASERBENCH_*`` environment variable, in one table, read at call time.

No module reads ``os.environ`` for a ``LASERBENCH_*`` name except through the functions below,
and none reads it at import: a test (or a sweep worker) that sets a variable sees it take effect
on the next call.

======================== =============================================== ===================
variable                 what it does                                    default
======================== =============================================== ===================
LASERBENCH_CACHE         render/result cache folder (``--cache`` wins)   XDG cache folder
LASERBENCH_VARIANT       Mitsuba variant (``--variant`` wins)            GPU, else LLVM mono
LASERBENCH_SCENE_PATH    extra folders searched for scenes by name       (none)
                         (``os.pathsep``-separated, before the bench's)
LASERBENCH_RENDER_THREADS Dr.Jit threads per render (a sweep worker's    worker's Dask
                         default is its Dask thread count)               threads / Dr.Jit's
LASERBENCH_MAX_MESH_MB   largest mesh file a scene may load, MB          1024
LASERBENCH_DEBUG         print tracebacks behind one-line errors         off
LASERBENCH_GOLDENS       folder of the regression goldens                tests/data/goldens
LASERBENCH_REGEN_GOLDENS regenerate the goldens before checking them     off
LASERBENCH_TEST_MARK     (tests only) a file hostile test plugins mark   (unset)
======================== =============================================== ===================

Below the variables: the defaults of the isolation limits, defined once here for the runner
(:class:`bench.pipeline.isolation.runner.ExtractorRunner`) and the CLI options that override them.
"""

from __future__ import annotations

import os
from pathlib import Path

from bench.errors import UserInputError

CACHE = "LASERBENCH_CACHE"
VARIANT = "LASERBENCH_VARIANT"
SCENE_PATH = "LASERBENCH_SCENE_PATH"
RENDER_THREADS = "LASERBENCH_RENDER_THREADS"
MAX_MESH_MB = "LASERBENCH_MAX_MESH_MB"
DEBUG = "LASERBENCH_DEBUG"
GOLDENS = "LASERBENCH_GOLDENS"
REGEN_GOLDENS = "LASERBENCH_REGEN_GOLDENS"
TEST_MARK = "LASERBENCH_TEST_MARK"

#: Every variable above, for docs and checks.
ALL = (CACHE, VARIANT, SCENE_PATH, RENDER_THREADS, MAX_MESH_MB, DEBUG, GOLDENS, REGEN_GOLDENS, TEST_MARK)

# Defaults of the isolation limits (options, not environment variables).
#: Per-call limit of an isolated extractor, s (``--timeout``; the runner's ``timeout_s``).
EXTRACTOR_TIMEOUT_S = 30.0
#: Address space an isolated extractor call may add, MiB (``--memory-limit``; ``memory_mb``).
EXTRACTOR_MEMORY_MB = 2048
#: Limit for an isolation worker to start and import its plugin, s (``startup_timeout_s``).
WORKER_STARTUP_TIMEOUT_S = 60.0


def raw(name: str) -> str:
    """The variable's text, stripped ('' when unset). ``name`` must be one of :data:`ALL`."""
    if name not in ALL:
        raise KeyError(f"{name} is not a laserbench setting (known: {', '.join(ALL)})")
    return os.environ.get(name, "").strip()


def flag(name: str) -> bool:
    """True when the variable is set to anything but '', '0', 'false', 'no' or 'off'."""
    return raw(name).lower() not in ("", "0", "false", "no", "off")


def cache_dir() -> Path | None:
    """``$LASERBENCH_CACHE`` (``~`` expanded), or None when unset."""
    text = raw(CACHE)
    return Path(text).expanduser() if text else None


def default_cache_dir() -> Path:
    """The cache folder when no ``--cache`` is given: ``$LASERBENCH_CACHE``, else
    ``$XDG_CACHE_HOME/laserbench`` (an absolute XDG path only), else ``~/.cache/laserbench``.

    For code below the pipeline layer (a usermesh conversion in ``bench.render``);
    ``bench.pipeline.frames.cache_folder.cache_dir`` resolves the same folder and adds ``--cache``.
    """
    env = cache_dir()
    if env is not None:
        return env
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "laserbench"
    return Path.home() / ".cache" / "laserbench"


def variant() -> str | None:
    """``$LASERBENCH_VARIANT``, or None when unset."""
    return raw(VARIANT) or None


def scene_path() -> list[Path]:
    """The folders of ``$LASERBENCH_SCENE_PATH`` in order (empty entries skipped)."""
    return [Path(p) for p in os.environ.get(SCENE_PATH, "").split(os.pathsep) if p]


def render_threads() -> int | None:
    """``$LASERBENCH_RENDER_THREADS`` as a whole number >= 1, None when unset.

    Raises :class:`~bench.errors.UserInputError` (a ValueError) naming the variable for anything else.
    """
    text = raw(RENDER_THREADS)
    if not text:
        return None
    if not text.isdigit() or int(text) < 1:
        raise UserInputError(f"{RENDER_THREADS} must be a whole number >= 1, got {text!r}")
    return int(text)


def max_mesh_mb() -> float | None:
    """``$LASERBENCH_MAX_MESH_MB`` in MB, None when unset or not a positive number."""
    text = raw(MAX_MESH_MB)
    try:
        value = float(text) if text else None
    except ValueError:
        return None
    return value if value is not None and value > 0 else None


def debug() -> bool:
    """``$LASERBENCH_DEBUG``: show tracebacks behind the one-line errors."""
    return flag(DEBUG)


def goldens_dir() -> Path | None:
    """``$LASERBENCH_GOLDENS``, or None when unset."""
    text = raw(GOLDENS)
    return Path(text).expanduser() if text else None


def regen_goldens() -> bool:
    """``$LASERBENCH_REGEN_GOLDENS``: regenerate the goldens before checking them."""
    return flag(REGEN_GOLDENS)


def test_mark() -> str | None:
    """``$LASERBENCH_TEST_MARK`` (used only by the test suite's hostile plugins)."""
    return raw(TEST_MARK) or None

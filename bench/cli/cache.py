"""``laserbench cache info|prune``: what the render and result caches hold, and shrinking them
(:mod:`bench.pipeline.frames.cache_upkeep`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.errors import UserInputError

app = typer.Typer(
    name="cache", help="What the cache holds (info) and shrinking it (prune).", no_args_is_help=True
)

CacheOption = Annotated[
    Path | None, typer.Option(help="Cache folder (default: $LASERBENCH_CACHE or ~/.cache/laserbench).")
]


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def _when(t: float) -> str:
    import time

    return time.strftime("%Y-%m-%d %H:%M", time.localtime(t))


@app.command()
def info(cache: CacheOption = None):
    """Entries per kind (frames, extractor results, probes), total size, oldest and newest."""
    from bench.pipeline.frames.cache_folder import cache_dir
    from bench.pipeline.frames.cache_upkeep import entries

    root = cache_dir(cache)
    listed = entries(root)
    typer.echo(f"cache {root}: {len(listed)} entries, {_size(sum(e.bytes for e in listed))}")
    kinds: dict[str, list] = {}
    for e in listed:
        kinds.setdefault(e.kind, []).append(e)
    for kind, group in sorted(kinds.items()):
        typer.echo(f"  {kind}: {len(group)} entries, {_size(sum(e.bytes for e in group))}")
    if listed:
        typer.echo(f"  oldest {_when(listed[0].mtime)}, newest {_when(listed[-1].mtime)}")


@app.command()
def prune(
    older_than: Annotated[
        float | None, typer.Option(help="Remove entries older than this many days.")
    ] = None,
    max_size: Annotated[
        float | None,
        typer.Option(help="Then remove the oldest entries until the cache holds at most this many GB."),
    ] = None,
    cache: CacheOption = None,
):
    """Remove old entries, or the oldest until under a size; entries in use are left alone."""
    import math

    from bench.pipeline.frames.cache_folder import cache_dir
    from bench.pipeline.frames.cache_upkeep import IN_USE_S
    from bench.pipeline.frames.cache_upkeep import prune as prune_cache

    if older_than is None and max_size is None:
        raise UserInputError("cache prune needs --older-than DAYS, --max-size GB or both")
    for option, value in (("--older-than", older_than), ("--max-size", max_size)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise UserInputError(f"{option} must be a finite number >= 0, got {value:g}")
    root = cache_dir(cache)
    removed, kept = prune_cache(
        root,
        older_than_s=None if older_than is None else older_than * 86400.0,
        max_bytes=None if max_size is None else max_size * 1e9,
    )
    typer.echo(
        f"cache {root}: removed {len(removed)} entries ({_size(sum(e.bytes for e in removed))}), "
        f"kept {len(kept)} ({_size(sum(e.bytes for e in kept))}; entries of the last {IN_USE_S:.0f} s "
        "are always kept)"
    )

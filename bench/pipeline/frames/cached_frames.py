"""The one cache-or-render function: a frame from the render cache when it is fresh, else built.

Every command that needs a frame (``render``, ``run``, ``scan``, the calibration fit) goes through
:func:`obtain`, so the freshness rule lives in one place:

1. The cache key (``bench.pipeline.frames.frame.FrameRequest.key``) is computed before anything is
   loaded, from the scene file, the parameters, the package versions, the render-code hash and
   the seed.
2. A cached entry carries the manifest of every file the scene read when it was rendered
   (``meta["inputs"]``, see ``bench.render.scene_inputs``). If any of them changed (an edited STL,
   a helper module, an XML include), the entry is stale: it is discarded and the frame rebuilt.
3. The frame's *content key* -- the cache key plus the manifest's digest -- identifies what the
   extractors see; memoised extractor results are keyed by it.

``meta["cache"]`` says ``"hit"`` or ``"miss"``. An unusable cache costs speed, not results: the
frame is still returned, with one warning per cache folder and process (``cache.store_or_warn``).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

from bench.pipeline.frames import render_cache as cache
from bench.pipeline.frames.frame import Frame
from bench.render import scene_inputs


def content_key(key: str, inputs: dict | None) -> str:
    """The cache key joined with the digest of the scene's input manifest (64 hex)."""
    digest = scene_inputs.manifest_digest(inputs) if inputs else ""
    return hashlib.sha256(f"{key}|{digest}".encode()).hexdigest()


def obtain(
    scene_file: Path,
    key: str,
    build: Callable[[], Frame],
    *,
    root: str | os.PathLike | None,
    store_async: Callable | None = None,
) -> tuple[Frame, str, bool]:
    """``(frame, content key, hit)``: the fresh cached frame for ``key``, else ``build()`` stored.

    Parameters
    ----------
    scene_file : Path
        The scene's file; the manifest's paths are relative to its folder.
    key : str
        From ``FrameRequest.key`` / ``frame_key``.
    build : callable
        Makes the frame on a miss (``produce_frame`` or a scan's per-frame builder).
    root : path or None
        Cache folder; None disables the cache (always built).
    store_async : callable, optional
        ``store_async(fn, *args, **kwargs)`` runs the store elsewhere (a scan overlaps it with
        the next render); default: stored before returning.
    """
    frame = None
    if root is not None:
        try:
            frame = cache.load(key, root=root)
        except OSError:
            frame = None  # an unreadable cache folder is a miss
        if frame is not None and not scene_inputs.manifest_is_current(scene_file, frame.meta.get("inputs")):
            cache.discard(key, root=root)
            frame = None
    hit = frame is not None
    if frame is None:
        frame = build()
        if root is not None:  # an unusable cache is one warning per process (store_or_warn)
            if store_async is not None:
                store_async(cache.store_or_warn, key, frame, root=root, compress=False)
            else:
                cache.store_or_warn(key, frame, root=root)
    frame.meta["cache"] = "hit" if hit else "miss"
    return frame, content_key(key, frame.meta.get("inputs")), hit


def scene_frame(
    source,
    *,
    root: str | os.PathLike | None,
    variant: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
    params: dict | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Frame, str, bool]:
    """A scene's whole frame (``produce_frame``) through the render cache: ``(frame, content key,
    hit)``; ``params`` are scene parameter overrides (``--set``), part of the key.

    One :class:`~bench.pipeline.frames.frame.FrameRequest` carries the request down: the key is
    computed once (the scene file read and hashed once), and on a miss the same request is built.
    """
    from bench.pipeline.frames.frame import FrameRequest, build_frame

    request = FrameRequest(source, variant=variant, spp=spp, seed=seed, params=params)
    return obtain(source.path, request.key, lambda: build_frame(request, progress=progress), root=root)

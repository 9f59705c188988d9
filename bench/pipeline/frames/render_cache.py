"""Content-addressed render cache: a frame rendered once is never rendered again.

The key (:func:`cache_key`) hashes everything that changes pixels: the scene's content hash, the
render parameters, the package versions and the seed. Re-running the main job after adding or
changing an extractor therefore finds every frame here, and the warm path imports neither
Mitsuba nor Dr.Jit (nothing to compile): only numpy, the bench's file readers and dataclasses.

The cache folder (:func:`cache_dir`) and its upkeep, shared with the extractor results and the
interreflection probes, are :mod:`bench.pipeline.frames.cache_folder` (re-exported here).

Entry layout (one frame per entry, a folder named by the 64-hex key)::

    KEY/arrays.npz      frame (counts), laser, ambient (radiance) and the truth table's
                        columns (truth_col, truth_row, ...: TruthTable.to_arrays) -- npz
    KEY/manifest.json   format, key, sha256 + size of the npz, array dtypes/shapes,
                        calibration, sensor settings, meta; plus a sha256 of itself

An entry is built in ``KEY.tmp-HOST.PID-XXXX/`` and renamed onto ``KEY/`` in one ``os.replace``, so readers
see a complete entry or none. Two writers of one key both build privately; the second rename
fails on the existing folder and, if that entry verifies, the second writer keeps it (same key,
same content). :func:`load` verifies every checksum before use; a missing file, truncated or
flipped byte, unparsable JSON or an older format is a miss, and the entry is renamed aside and
deleted so the next :func:`store` can write it afresh.

Faults: an unusable cache (read-only, full, its root a file) costs speed, never results: writers
go through :func:`store_or_warn`, which says so once per process (:func:`warn_unusable`) and goes
on.

Compression: ``np.savez_compressed``: a 640x480 8-bit ``profile_target`` frame is about 4x smaller
compressed (2.80 MB plain; a textbook frame 0.15 vs 2.79 MB) and costs more to store (118 ms vs
19 ms, measured once on 2 CPU cores). What a warm frame costs to load and verify, compressed and
not, is measured by ``laserbench perf``: ``results/perf/perf.md`` (table "Rendering", rows
"cached frame") and ``perf.json`` ``figures`` ``render/cached_load_*_s``; a compressed entry's
size is ``sweep.per_cell.cache_entry_bytes`` there.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import os
import re
import shutil
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio, jsonutil
from bench.model.calibration import Calibration
from bench.model.sensor import SensorSettings
from bench.model.truthtable import TruthTable
from bench.pipeline.frames.cache_folder import (
    ENV_VAR,
    cache_dir,
    own_dir,
    sweep_abandoned,
    warn_unusable,
    writer_tag,
)
from bench.pipeline.frames.frame import Frame

__all__ = [
    "ENV_VAR",
    "FORMAT",
    "cache_dir",
    "cache_key",
    "discard",
    "entry_path",
    "load",
    "own_dir",
    "store",
    "store_or_warn",
    "sweep_abandoned",
    "warn_unusable",
    "writer_tag",
]

#: Bump when the entry layout or Frame reconstruction changes: old entries become misses.
#: 2: the truth table is binary columns in the npz (1: a truth.csv beside it, ~2.7 ms a frame
#: to parse on load and 1 ms to format on store).
FORMAT = 2
ARRAYS = ("frame", "laser", "ambient")
#: The truth table's columns in the npz: "truth_" + TruthTable.to_arrays' names.
TRUTH_PREFIX = "truth_"
NPZ_NAME = "arrays.npz"
MANIFEST_NAME = "manifest.json"

_KEY_RE = re.compile(r"^[0-9a-f]{64}$")
_log = logging.getLogger("laserbench.cache")


class _CorruptEntry(Exception):
    """An entry exists but cannot be trusted (message: why)."""


# ----------------------------------------------------------------------------- directory and key


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")


def cache_key(scene_hash: str, params: Mapping, versions: Mapping, seed: int | None) -> str:
    """sha256 (64 hex) of a canonical JSON of everything that changes a frame's pixels.

    Parameters
    ----------
    scene_hash : str
        Content hash of the scene (``bench.render.scene.scene_hash``).
    params : dict
        Render parameters: spp, variant, band/crop settings, overrides... Values are hashed as
        JSON text, so ``64`` and ``64.0`` give different keys (a spurious miss, never a wrong
        hit); tuples and lists are the same.
    versions : dict
        Package versions (``bench.pipeline.frames.frame.versions()``).
    seed : int or None
        Noise seed.
    """
    if not isinstance(scene_hash, str) or not scene_hash:
        raise ValueError(f"cache_key: scene_hash must be a non-empty string, got {scene_hash!r}")
    for name, value in (("params", params), ("versions", versions)):
        if not isinstance(value, Mapping):
            raise ValueError(f"cache_key: {name} must be a dict, got {type(value).__name__}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
        raise ValueError(f"cache_key: seed must be an int or None, got {seed!r}")
    document = {
        "format": FORMAT,
        "scene_hash": scene_hash,
        "params": jsonutil.to_json(params, nonfinite="reject", where="cache_key: params"),
        "versions": jsonutil.to_json(versions, nonfinite="reject", where="cache_key: versions"),
        "seed": None if seed is None else int(seed),
    }
    return hashlib.sha256(_canonical(document)).hexdigest()


def _check_key(key: Any, what: str) -> str:
    # Keys become folder names: only accept what cache_key makes (no path tricks).
    if not isinstance(key, str) or not _KEY_RE.match(key):
        raise ValueError(f"{what}: key must be 64 lowercase hex digits from cache_key(), got {key!r}")
    return key


def entry_path(key: str, root: str | os.PathLike | None = None) -> Path:
    """Folder of the entry for ``key`` under :func:`cache_dir` ``(root)`` (may not exist)."""
    return cache_dir(root) / _check_key(key, "entry_path")


# Frame.meta must come back equal, but JSON has no tuples and no NaN/inf: bench.jsonutil tags them.

# ----------------------------------------------------------------------------------------- store


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _check_frame(frame: Any) -> None:
    if not isinstance(frame, Frame):
        raise ValueError(
            f"cache.store: frame must be a bench.pipeline.frames.frame.Frame, got {type(frame).__name__}"
        )
    for name in ARRAYS:
        arr = getattr(frame, name)
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "uif" or arr.ndim != 2:
            raise ValueError(f"cache.store: frame.{name} must be a 2-D numeric ndarray")
    if not isinstance(frame.settings, SensorSettings):
        raise ValueError("cache.store: frame.settings must be a SensorSettings")
    if not isinstance(frame.calibration, Calibration) or not isinstance(frame.truth, TruthTable):
        raise ValueError("cache.store: frame.calibration / frame.truth have the wrong type")


def store_or_warn(key: str, frame: Frame, *, root: str | os.PathLike | None = None, compress: bool = True):
    """:func:`store`, but an unusable cache is one warning (per process) instead of an error.

    Returns the entry folder, or None when nothing could be stored.
    """
    try:
        return store(key, frame, root=root, compress=compress)
    except OSError as exc:
        warn_unusable(root, exc)
        return None


def store(key: str, frame: Frame, *, root: str | os.PathLike | None = None, compress: bool = True) -> Path:
    """Store one frame under ``key``; returns the entry folder.

    Parameters
    ----------
    key : str
        From :func:`cache_key`.
    frame : Frame
        Arrays (any 2-D numeric dtype, stored bit-exactly), truth, calibration, settings and a
        JSON-like ``meta`` (dicts with str keys, lists, tuples, str, bool, int, float incl.
        NaN/inf, None; numpy scalars come back as Python numbers).
    root : str or PathLike, optional
        Cache directory (see :func:`cache_dir`); created if needed.
    compress : bool
        Deflate the arrays (4x smaller, ~100 ms per full frame); scans store band-sized frames
        uncompressed so caching stays a small part of the per-frame time.

    Notes
    -----
    If a valid entry for ``key`` already exists (another writer won), it is kept.
    """
    _check_key(key, "cache.store")
    _check_frame(frame)
    body = {
        "format": FORMAT,
        "key": key,
        "arrays": {
            n: {"dtype": getattr(frame, n).dtype.str, "shape": list(getattr(frame, n).shape)} for n in ARRAYS
        },
        "calibration": frame.calibration.to_json(),
        "settings": jsonutil.to_json(
            dataclasses.asdict(frame.settings), nonfinite="tag", where="cache.store: frame.settings"
        ),
        "meta": jsonutil.to_json(frame.meta, nonfinite="tag", where="cache.store: frame.meta"),
    }
    buffer = io.BytesIO()
    truth = {TRUTH_PREFIX + n: a for n, a in frame.truth.to_arrays().items()}
    (np.savez_compressed if compress else np.savez)(buffer, **{n: getattr(frame, n) for n in ARRAYS}, **truth)
    npz = buffer.getvalue()

    directory = cache_dir(root)
    directory.mkdir(parents=True, exist_ok=True)
    sweep_abandoned(directory)
    final = directory / key
    tmp = Path(tempfile.mkdtemp(dir=directory, prefix=f"{key}.tmp-{writer_tag()}-"))
    try:
        # Plain writes, no fsync: the folder is private until it is renamed into place whole, and
        # a file the system lost in a crash fails its sha256 on load (the entry is then a miss).
        # The fsyncs were ~1.7 ms of every scan frame.
        body["files"] = {NPZ_NAME: {"sha256": _sha256(npz), "bytes": len(npz)}}
        manifest = fileio.json_text({"body": body, "body_sha256": _sha256(_canonical(body))})
        for name, data in ((NPZ_NAME, npz), (MANIFEST_NAME, manifest.encode("utf-8"))):
            (tmp / name).write_bytes(data)
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a shared cache wants the umask
        _publish(tmp, final, key)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already when the rename succeeded
    # Crashed writers' unfinished entries went in `sweep_abandoned` (once per process and folder:
    # a glob of the folder after every store was ~1 ms of each scan frame, more as it filled).
    return final


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish(tmp: Path, final: Path, key: str) -> None:
    """Rename the finished ``tmp`` folder onto ``final``; an existing valid entry wins."""
    for _ in range(3):
        try:
            os.replace(tmp, final)  # atomic; refuses a non-empty target folder
            return
        except OSError:
            if not final.exists() and not final.is_symlink():
                continue  # it vanished (quarantined by a reader): try again
        try:
            _read_entry(final, key)
            return  # a concurrent writer stored the same key first: keep theirs
        except _CorruptEntry as why:
            _quarantine(final, None, why)
    raise OSError(f"cache.store: could not publish entry {final} (it keeps reappearing)")


def _quarantine(entry: Path, identity: tuple[int, int] | None, why: Exception) -> None:
    """Rename a bad entry aside (atomic, so no reader sees it half-deleted), then delete it."""
    try:
        if identity is not None:
            st = entry.stat()
            if (st.st_dev, st.st_ino) != identity:
                return  # replaced by a new entry since we read it: not ours to discard
        aside = Path(tempfile.mkdtemp(dir=entry.parent, prefix=f"{entry.name}.bad-"))
        os.replace(entry, aside / "entry")
    except OSError:
        return  # someone else moved it first
    _log.warning("cache: discarded corrupt entry %s (%s)", entry.name[:12], why)
    shutil.rmtree(aside, ignore_errors=True)


def discard(key: str, *, root: str | os.PathLike | None = None) -> None:
    """Remove the entry for ``key`` if there is one (its scene inputs changed: stale, not corrupt).

    Renamed aside first, so a concurrent reader sees the whole entry or none."""
    entry = cache_dir(root) / _check_key(key, "cache.discard")
    if not entry.exists():
        return
    try:
        aside = Path(tempfile.mkdtemp(dir=entry.parent, prefix=f"{entry.name}.stale-"))
        os.replace(entry, aside / "entry")
    except OSError:
        return  # gone already, or an unwritable cache: the caller renders anyway
    shutil.rmtree(aside, ignore_errors=True)


# ------------------------------------------------------------------------------------------ load


#: Largest manifest read, bytes (a few kB in practice): a manifest replaced by a link to
#: ``/dev/zero`` or a huge sparse file is damage, discarded without reading it.
MAX_MANIFEST_BYTES = 16 * 2**20


def _read_verified(entry: Path, name: str, files: Mapping) -> bytes:
    try:
        expected = files[name]
        size = int(expected["bytes"])
        # Regular files of exactly the manifest's size only: a link to /dev/zero or a sparse
        # 40 GB file in the entry is damage, found without reading it.
        data = fileio.read_bounded(entry / name, size, "cache file")
    except fileio.InputFileError as exc:
        raise _CorruptEntry(str(exc)) from None
    except (OSError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise _CorruptEntry(f"{name} unreadable: {type(exc).__name__}") from None
    if not isinstance(expected, Mapping) or len(data) != expected.get("bytes"):
        raise _CorruptEntry(f"{name} has {len(data)} bytes, manifest says otherwise")
    if _sha256(data) != expected.get("sha256"):
        raise _CorruptEntry(f"{name} checksum mismatch")
    return data


def _read_entry(entry: Path, key: str) -> Frame:
    """Read and verify one entry; raises _CorruptEntry on anything amiss."""
    try:
        document = json.loads(
            fileio.read_text_bounded(entry / MANIFEST_NAME, MAX_MANIFEST_BYTES, "cache manifest")
        )
        body = document["body"]
        if _sha256(_canonical(body)) != document["body_sha256"]:
            raise _CorruptEntry("manifest checksum mismatch")
    except _CorruptEntry:
        raise
    except fileio.InputFileError as exc:
        raise _CorruptEntry(str(exc)) from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise _CorruptEntry(f"manifest unreadable: {type(exc).__name__}") from None
    try:
        if body["format"] != FORMAT:
            raise _CorruptEntry(f"format {body['format']!r}, expected {FORMAT}")
        if body["key"] != key:
            raise _CorruptEntry("manifest names another key")
        npz = _read_verified(entry, NPZ_NAME, body["files"])
        with np.load(io.BytesIO(npz), allow_pickle=False) as archive:
            truth_names = [n for n in archive.files if n.startswith(TRUTH_PREFIX)]
            if sorted(set(archive.files) - set(truth_names)) != sorted(ARRAYS):
                raise _CorruptEntry(f"npz holds {sorted(archive.files)}")
            arrays = {n: archive[n] for n in ARRAYS}
            truth = TruthTable.from_arrays({n[len(TRUTH_PREFIX) :]: archive[n] for n in truth_names})
        for n, spec in body["arrays"].items():
            if arrays[n].dtype.str != spec["dtype"] or list(arrays[n].shape) != spec["shape"]:
                raise _CorruptEntry(
                    f"array {n} is {arrays[n].dtype}{arrays[n].shape}, manifest says otherwise"
                )
        calibration = Calibration.from_json(body["calibration"])
        settings = SensorSettings(**jsonutil.from_tagged(body["settings"]))
        meta = jsonutil.from_tagged(body["meta"])
    except _CorruptEntry:
        raise
    except (OSError, ValueError, KeyError, TypeError, AttributeError, zipfile.BadZipFile, EOFError) as exc:
        raise _CorruptEntry(f"{type(exc).__name__}: {exc}") from None
    return Frame(arrays["frame"], arrays["laser"], arrays["ambient"], truth, calibration, settings, meta)


def load(key: str, *, root: str | os.PathLike | None = None) -> Frame | None:
    """The cached frame for ``key``, or None on a miss.

    A corrupt or partial entry (checksum mismatch, truncated or missing file, unparsable JSON,
    older :data:`FORMAT`) is a miss: it is discarded (logged as a warning on
    ``laserbench.cache``) and never returned.

    Parameters
    ----------
    key : str
        From :func:`cache_key`.
    root : str or PathLike, optional
        Cache directory (see :func:`cache_dir`).

    Returns
    -------
    Frame or None
        Arrays bit-exact, truth/calibration/settings/meta equal to what was stored.
    """
    _check_key(key, "cache.load")
    sweep_abandoned(root)
    entry = cache_dir(root) / key
    try:
        st = entry.stat()
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as why:  # a symlink loop in the entry's place: damage
        _quarantine(entry, None, why)
        return None
    try:
        return _read_entry(entry, key)
    except _CorruptEntry as why:
        _quarantine(entry, (st.st_dev, st.st_ino), why)
        return None

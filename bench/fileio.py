"""Reading and writing bench files (PNG, EXR, CSV, JSON, text), every write atomic.

Each writer renders into a temporary file in the target's directory and ``os.replace``s it onto
the target, so a crash or a bad argument never leaves a half-written file: the target is either
the old file or the complete new one. Temporary names start with ``.`` and end with ``.tmp``.

This module never imports Mitsuba.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.errors import UserInputError

__all__ = [
    "read_exr",
    "read_bounded",
    "read_frames",
    "read_png",
    "read_text_bounded",
    "safe_filename",
    "json_text",
    "write_csv_columns",
    "write_csv_rows",
    "write_exr",
    "write_json",
    "write_png",
    "write_text",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Run ``write(tmp_path)`` on a temp file beside ``path``, then rename it onto ``path``.

    A write that fails for want of space (or any other OSError naming no file, or the temporary
    one) is raised as an OSError naming ``path``, so the one-line message says which output
    could not be written; ``path`` itself is untouched (the temporary file is removed).
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    try:
        try:
            write(tmp)
            # mkstemp creates 0600; give the file the permissions a plain open() would have.
            os.chmod(tmp, 0o666 & ~_umask())
        except OSError as exc:
            if exc.errno is None or exc.filename not in (None, tmp):
                raise
            raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
        except RuntimeError as exc:  # OpenEXR reports a failed write as a RuntimeError
            code = _disk_errno(exc, target.parent)
            if code is None:
                raise
            raise OSError(code, os.strerror(code), str(target)) from exc
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return target


def _disk_errno(exc: BaseException, folder: Path) -> int | None:
    """ENOSPC/EDQUOT when a library's write error ``exc`` means a full disk or quota, else None.

    Read from the message (the library's text of the C error) or, failing that, from the folder's
    free space: a library that wraps errno in its own exception keeps no errno to test.
    """
    import errno

    text = str(exc).lower()
    if "no space left" in text:
        return errno.ENOSPC
    if "quota" in text:
        return errno.EDQUOT
    try:
        if os.statvfs(folder).f_bavail == 0:
            return errno.ENOSPC
    except OSError:
        pass
    return None


def _write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    return _atomic_write(path, write)


# --------------------------------------------------------------------------------------------- PNG

PNG_COMPRESS_LEVEL = 3


def write_png(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Write a grayscale frame as PNG (true 16-bit for uint16).

    Parameters
    ----------
    path : str or PathLike
        Target file; its directory must exist.
    array : (H, W) uint8 or uint16
        Pixel values in counts.

    Returns
    -------
    Path
        The written path.
    """
    from PIL import Image  # local: keeps `import bench.fileio` cheap

    arr = np.asarray(array)
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"write_png: array must be a non-empty 2-D (H, W) image, got shape {arr.shape}")
    if arr.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_png: array dtype must be uint8 or uint16, got {arr.dtype}")
    image = Image.fromarray(np.ascontiguousarray(arr))  # mode "L" or "I;16"
    # zlib level 3: a third of the default level's (6) time for files ~15 % larger; frames are
    # written on every run, also when the render came from the cache.
    return _atomic_write(path, lambda tmp: image.save(tmp, format="PNG", compress_level=PNG_COMPRESS_LEVEL))


def read_png(path: str | os.PathLike) -> np.ndarray:
    """Read a grayscale PNG.

    Returns
    -------
    (H, W) uint8 or uint16
        uint8 for 8-bit files, uint16 for 16-bit files.
    """
    from PIL import Image

    with Image.open(path) as image:
        mode = image.mode
        if mode in ("L", "1"):
            return np.asarray(image.convert("L"), dtype=np.uint8).copy()
        if mode.startswith("I;16") or mode == "I":
            arr = np.asarray(image)
            if arr.dtype != np.uint16:
                if arr.min() < 0 or arr.max() > 65535:
                    raise ValueError(f"read_png: {path} holds values outside 0..65535")
                arr = arr.astype(np.uint16)
            return arr.copy()
    raise ValueError(f"read_png: {path} is mode {mode!r}, expected 8- or 16-bit grayscale")


# --------------------------------------------------------------------------------------------- EXR


def write_exr(path: str | os.PathLike, channels: Mapping[str, np.ndarray]) -> Path:
    """Write named float channels to a lossless (ZIP) scanline OpenEXR file.

    Parameters
    ----------
    path : str or PathLike
        Target file; its directory must exist.
    channels : dict of str -> (H, W) float32 (or float16)
        All channels share one shape. float32 is stored bit-exactly (NaN included).
    """
    import OpenEXR

    if not isinstance(channels, Mapping) or not channels:
        raise ValueError("write_exr: channels must be a non-empty dict of name -> (H, W) array")
    shape = None
    prepared: dict[str, np.ndarray] = {}
    for name, value in channels.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"write_exr: channel names must be non-empty strings, got {name!r}")
        arr = np.asarray(value)
        if arr.ndim != 2 or arr.size == 0:
            raise ValueError(f"write_exr: channel {name!r} must be a non-empty 2-D array, got {arr.shape}")
        if arr.dtype not in (np.float32, np.float16):
            raise ValueError(
                f"write_exr: channel {name!r} has dtype {arr.dtype}, expected float32 (cast with .astype)"
            )
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise ValueError(f"write_exr: channel {name!r} has shape {arr.shape}, expected {shape}")
        prepared[name] = np.ascontiguousarray(arr)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    return _atomic_write(path, lambda tmp: OpenEXR.File(header, prepared).write(tmp))


def read_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read every channel of an OpenEXR file.

    Returns
    -------
    dict of str -> (H, W) ndarray
        One array per channel, in the file's dtype (float32 for files from :func:`write_exr`).
        Channels named R/G/B are kept separate (never merged into an RGB array).
    """
    import OpenEXR

    if not Path(path).is_file():
        raise FileNotFoundError(f"read_exr: no such file {str(path)!r}")
    exr = OpenEXR.File(str(path), separate_channels=True)
    return {name: np.asarray(ch.pixels).copy() for name, ch in exr.channels().items()}


# ------------------------------------------------------------------------------------ CSV/JSON/text


def _csv_cell(value: Any) -> str:
    """Format one CSV cell: None/NaN -> empty, floats round-trip exactly, bools as 1/0."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isnan(v):
            return ""
        return repr(v)  # shortest repr that round-trips ("inf" / "-inf" for infinities)
    return str(value)


def write_csv_rows(
    path: str | os.PathLike,
    fieldnames: Sequence[str],
    rows: Iterable[Mapping[str, Any] | Sequence[Any]],
) -> Path:
    """Write a CSV file with a header line.

    Parameters
    ----------
    path : str or PathLike
        Target file.
    fieldnames : sequence of str
        Header, in column order.
    rows : iterable of dict or sequence
        A dict row must have exactly the header's keys; a sequence row one value per column.
        Cells: None and NaN are written empty, floats with the shortest exact repr, bools as 1/0.
    """
    return _write_bytes_atomic(path, csv_text(fieldnames, rows).encode("utf-8"))


def csv_text(fieldnames: Sequence[str], rows: Iterable[Mapping[str, Any] | Sequence[Any]]) -> str:
    """The text :func:`write_csv_rows` writes, cell for cell (for comparing a table with a file)."""
    fieldnames = list(fieldnames)
    if not fieldnames:
        raise ValueError("csv_text: fieldnames is empty")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(fieldnames)
    for i, row in enumerate(rows):
        if isinstance(row, Mapping):
            if set(row) != set(fieldnames):
                missing, extra = set(fieldnames) - set(row), set(row) - set(fieldnames)
                raise ValueError(
                    f"csv_text: row {i} keys differ from fieldnames "
                    f"(missing {sorted(missing)}, extra {sorted(extra)})"
                )
            values = [row[k] for k in fieldnames]
        else:
            values = list(row)
            if len(values) != len(fieldnames):
                raise ValueError(f"csv_text: row {i} has {len(values)} cells, expected {len(fieldnames)}")
        writer.writerow([_csv_cell(v) for v in values])
    return buf.getvalue()


#: Where Python's float repr writes positional digits (it switches to an exponent below 1e-4 and
#: from 1e16 on): there, and at zero, msgspec's JSON numbers are the same text.
_POSITIONAL_REPR = (1e-4, 1e16)


def _numeric_rows_text(columns: list[np.ndarray]) -> str:
    """The CSV rows (no header) of equal-length 1-D bool, int and float columns, as
    :func:`_csv_cell` writes each cell, formatted in C.

    msgspec writes ints as ``str`` does and every float with the shortest digits that read back
    exactly, as ``repr`` does: a scan's cloud (121k rows x 7) in ~0.13 s against ~0.37 s cell by
    cell. It differs only in notation outside :data:`_POSITIONAL_REPR` (``0.00001`` for
    ``1e-05``) and writes NaN and inf as ``null``: NaN becomes the empty cell, and the few rows
    holding an infinity or a float outside that range are written cell by cell. Byte for byte
    the text :func:`csv_text` gives.
    """
    import msgspec  # a dependency already (the sweep schema): C, shortest round-trip floats

    # bools as 1/0 (JSON would say true/false); float32 read as float64, as the cell writer does
    values = [c.astype(np.int64) if c.dtype.kind == "b" else c for c in columns]
    values = [c.astype(np.float64, copy=False) if c.dtype.kind == "f" else c for c in values]
    rows = list(zip(*(c.tolist() for c in values), strict=True))
    body = msgspec.json.encode(rows).decode("ascii")[2:-2]  # "[[1,2.5],[3,null]]" -> "1,2.5],[3,null"
    odd = np.zeros(len(rows), dtype=bool)
    for c in values:
        if c.dtype.kind == "f":
            size = np.abs(c)  # NaN compares False throughout: not odd, its "null" goes below
            odd |= (size > 0) & ~((size >= _POSITIONAL_REPR[0]) & (size < _POSITIONAL_REPR[1]))
    if odd.any():
        lines = body.split("],[")
        for i in np.flatnonzero(odd).tolist():
            lines[i] = ",".join(map(_csv_cell, rows[i]))
        body = "\n".join(lines)
    else:
        body = body.replace("],[", "\n")
    return body.replace("null", "") + "\n"


def _column_cells(name: str, values: np.ndarray) -> list[str]:
    """One 1-D column's cells as :func:`_csv_cell` formats them, converted in one pass."""
    arr = np.asarray(values)
    kind = arr.dtype.kind
    if kind == "b":
        return ["1" if v else "0" for v in arr.tolist()]
    if kind in "iu":
        return list(map(str, arr.tolist()))
    if kind == "f":
        arr = arr.astype(np.float64, copy=False)
        cells = list(map(repr, arr.tolist()))  # repr of a Python float: shortest exact, "inf"
        for i in np.flatnonzero(np.isnan(arr)).tolist():
            cells[i] = ""
        return cells
    if kind in "UO":
        cells = ["" if v is None else str(v) for v in arr.tolist()]
        # The csv module's minimal quoting for the texts that need it (a comma, quote or newline),
        # judged once per distinct text (a state column holds a handful).
        quoted = {
            v: csv_text(["x"], [[v]]).split("\n", 1)[1].rstrip("\n")
            for v in set(cells)
            if any(ch in v for ch in ',"\r\n')
        }
        return [quoted.get(v, v) for v in cells] if quoted else cells
    raise ValueError(
        f"csv_columns_text: column {name!r} has dtype {arr.dtype}, expected bool, int, float or str"
    )


def csv_columns_text(columns: Mapping[str, np.ndarray]) -> str:
    """The text :func:`write_csv_rows` writes for a table given column by column.

    Parameters
    ----------
    columns : dict of str -> (N,) bool, int, float or str array
        Header name -> the column's values, all of one length, in column order.

    Returns
    -------
    str
        Byte for byte what :func:`csv_text` gives for the same table as rows of Python scalars
        (NaN empty, floats with the shortest exact repr, bools as 1/0), formatted a column at a
        time: for a scan's ~120k points x 7 columns ~5 x faster than cell by cell.
    """
    names = list(columns)
    if not names:
        raise ValueError("csv_columns_text: no columns")
    arrays = [np.asarray(values) for values in columns.values()]
    for name, arr in zip(names, arrays, strict=True):
        if arr.ndim != 1:
            raise ValueError(f"csv_columns_text: column {name!r} must be 1-D, got shape {arr.shape}")
    lengths = {len(arr) for arr in arrays}
    if len(lengths) > 1:
        raise ValueError(f"csv_columns_text: columns differ in length ({sorted(lengths)})")
    header = csv_text(names, [])  # the csv module quotes the names exactly as for rows
    if all(arr.dtype.kind in "biuf" for arr in arrays):
        return header + _numeric_rows_text(arrays) if len(arrays[0]) else header
    cells = [_column_cells(name, arr) for name, arr in zip(names, arrays, strict=True)]
    if not cells[0]:
        return header
    return header + "\n".join(map(",".join, zip(*cells, strict=True))) + "\n"


def write_csv_columns(path: str | os.PathLike, columns: Mapping[str, np.ndarray]) -> Path:
    """Write a numeric table given column by column (:func:`csv_columns_text`), atomically."""
    return _write_bytes_atomic(path, csv_columns_text(columns).encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Plain-JSON view of ``obj`` for result files: NaN and inf become null (``bench.jsonutil``)."""
    from bench import jsonutil

    return jsonutil.to_json(obj, nonfinite="null", where="write_json")


def safe_filename(name: str, limit: int = 80) -> str:
    """A file name made from an arbitrary label (an extractor's name): no folder separators, no
    leading dot, no ``..``, nothing but letters, digits, ``-``, ``_`` and ``.``.

    A name that had to change gets a short hash of the original, so two labels never share a
    file (``a/b`` and ``a_b`` stay apart); a plain name stays as it is.
    """
    import hashlib
    import re

    text = str(name)
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", text).lstrip(".")[:limit] or "_"
    if safe == text:
        return safe
    return f"{safe}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def writable_dir(path: str | os.PathLike) -> Path:
    """Create the directory ``path`` and prove it writable; ValueError with one line otherwise."""
    if str(path) == "":
        raise ValueError("output directory is empty (''): name a folder")
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".laserbench-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"output directory {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


class FolderInUseError(UserInputError):
    """Another process holds the folder's lock (one line naming the folder)."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str) -> Iterator[Path]:
    """Hold an exclusive lock on the existing ``folder`` (``fcntl.flock`` on the folder itself, so
    no file is added) while the block runs; a second holder is refused at once with
    :class:`FolderInUseError` naming the folder.

    The lock is the kernel's: it ends with the process however it ends (kill -9 included), so
    nothing stale is ever left to block a later run.
    """
    import fcntl

    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderInUseError(
                f"{folder} is in use by another {what}; wait for it to finish or choose another folder"
            ) from None
        yield Path(folder)
    finally:
        os.close(fd)  # releases the lock


def write_tiff_float(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Write a 2-D float32 TIFF (atomically) through tifffile: a range image other tools read
    (NaN where invalid), one page, no compression."""
    import tifffile

    a = np.asarray(array)
    if a.ndim != 2 or a.dtype != np.float32:
        raise ValueError(f"write_tiff_float: need a 2-D float32 array, got {a.dtype} {a.shape}")

    def write(tmp: str) -> None:
        tifffile.imwrite(tmp, a, photometric="minisblack")

    return _atomic_write(path, write)


def json_text(obj: Any, *, indent: int = 2) -> str:
    """The text :func:`write_json` writes for ``obj``."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as strict JSON (numpy scalars/arrays converted; NaN and inf become null)."""
    return _write_bytes_atomic(path, json_text(obj, indent=indent).encode("utf-8"))


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a UTF-8 text file."""
    if not isinstance(text, str):
        raise ValueError(f"write_text: text must be str, got {type(text).__name__}")
    return _write_bytes_atomic(path, text.encode("utf-8"))


# ------------------------------------------------------------------------ bounded reading


class InputFileError(UserInputError):
    """A user's or a cache's file that cannot be read safely (one line naming the file)."""


def read_bounded(path: str | os.PathLike, limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes.

    A device (``/dev/zero``), a FIFO, a folder, or a link to one of them is refused, and so is a
    file whose size (sparse or not) exceeds ``limit``, before anything is read: reading such a
    file whole would exhaust memory or never end.

    Parameters
    ----------
    path : str or PathLike
    limit : int
        Largest accepted size, bytes.
    what : str
        What the file is, for the message (``"calibration"``, ``"sweep spec"``).

    Raises
    ------
    InputFileError
        One line naming ``what``, the file and the reason (missing, not a regular file, too big,
        unreadable).
    """
    import stat

    p = Path(path)
    try:
        st = os.stat(p)  # follows links: a link to /dev/zero is judged by /dev/zero
    except FileNotFoundError:
        raise InputFileError(f"{what} {p}: no such file") from None
    except OSError as exc:
        raise InputFileError(f"{what} {p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{what} {p}: not a regular file")
    if st.st_size > limit:
        raise InputFileError(f"{what} {p}: {st.st_size} bytes, over the limit of {limit} bytes")
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise InputFileError(f"{what} {p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if len(data) > limit:  # it grew while we read it
        raise InputFileError(f"{what} {p}: over the limit of {limit} bytes")
    return data


def read_text_bounded(path: str | os.PathLike, limit: int, what: str) -> str:
    """:func:`read_bounded` decoded as UTF-8 (InputFileError, one line, when it is not text)."""
    data = read_bounded(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{what} {path}: not UTF-8 text (byte {exc.start})") from None


# Camera images moved to their own leaf; these names stay importable from here.
from bench.camera_images import (  # noqa: E402, F401
    CHANNELS,
    IMAGE_SUFFIXES,
    MAX_PIXELS,
    PILLOW_SUFFIXES,
    ImageReadError,
    check_bits,
    read_frames,
)

"""Camera images a user brings to ``laserbench extract``: every format a well-kept library reads.

PNG (8/16-bit), JPEG, BMP, GIF, WebP, PNM and TGA through Pillow (grayscale, palette, RGB, RGBA);
TIFF through tifffile (multi-page stacks, 12 bits in 16); OpenEXR; NPY. A colour image needs a
channel (R, G, B or gray) unless its channels are equal. The pixel count is checked from the
header before decoding (:data:`MAX_PIXELS`, overridable per call): a small file that decodes to
gigabytes is refused, never allocated. NaN or inf pixels are refused naming the file.

A leaf: numpy, Pillow, tifffile and the bench's file readers only. Never imports Mitsuba.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench.errors import UserInputError

#: Formats read with Pillow (any of them may hold grayscale, palette or colour pixels).
PILLOW_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".gif", ".webp", ".pgm", ".ppm", ".pbm", ".pnm", ".tga")
#: File endings ``read_frames`` understands (a folder is scanned for these).
IMAGE_SUFFIXES = (*PILLOW_SUFFIXES, ".tif", ".tiff", ".exr", ".npy")
#: Channel choices for a colour image: one of its colour channels, or the luma (ITU-R BT.601).
CHANNELS = ("R", "G", "B", "gray")
#: Largest frame ``read_frames`` decodes, pixels per frame (100 Mpixel: a 10000 x 10000 frame,
#: 800 MB as float64). Checked from the file's header before anything is decoded, so a small
#: compressed file that expands to gigabytes (a "decompression bomb") is refused at once;
#: ``read_frames(max_pixels=...)`` overrides it.
MAX_PIXELS = 100_000_000
#: BT.601 luma weights of R, G, B (what Pillow's ``convert("L")`` uses).
_LUMA = (0.299, 0.587, 0.114)


class ImageReadError(UserInputError):
    """An image that cannot be read as frames (one line naming the file)."""


def _plain_frame(arr: np.ndarray, where: str) -> np.ndarray:
    """A 2-D frame as uint8, uint16 or float (other integer types widened to float64)."""
    if arr.ndim != 2 or arr.size == 0:
        raise ImageReadError(f"{where}: expected a 2-D grayscale frame, got shape {arr.shape}")
    if arr.dtype in (np.uint8, np.uint16) or np.issubdtype(arr.dtype, np.floating):
        return np.ascontiguousarray(arr)
    if np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool:
        return arr.astype(np.float64)
    raise ImageReadError(f"{where}: pixel type {arr.dtype} is not a grayscale intensity")


def _check_pixels(where: str, shape: Sequence[int], max_pixels: int | None) -> None:
    """ImageReadError when a frame of ``shape`` (H, W, ...) exceeds ``max_pixels``."""
    limit = MAX_PIXELS if max_pixels is None else int(max_pixels)
    dims = [int(v) for v in shape]
    pixels = math.prod(dims[:2]) if len(dims) >= 2 else math.prod(dims)
    if pixels > limit:
        size = " x ".join(str(v) for v in dims[:2][::-1])  # W x H, as image sizes are written
        raise ImageReadError(
            f"{where}: {size} = {pixels} pixels per frame, over the limit of {limit} (read_frames max_pixels)"
        )


def _check_channel(channel: str | None) -> str | None:
    if channel is None:
        return None
    key = {"r": "R", "g": "G", "b": "B", "gray": "gray", "grey": "gray"}.get(str(channel).strip().lower())
    return key if key is not None else str(channel)


def _pick_channel(rgb: np.ndarray, channel: str | None, where: str) -> tuple[np.ndarray, str | None]:
    """(H, W) frame from an (H, W, C>=3) colour array: the named channel, or the luma for
    ``gray``; a colour image with equal R, G and B needs no choice. Returns (frame, label tag)."""
    if channel is None:
        if np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2]):
            return rgb[..., 0], None  # a colour file holding a grayscale picture
        raise ImageReadError(
            f"{where}: a colour image; choose what to measure with --channel ({', '.join(CHANNELS)})"
        )
    if channel in ("R", "G", "B"):
        return rgb[..., "RGB".index(channel)], channel
    if channel == "gray":
        luma = rgb[..., 0] * _LUMA[0] + rgb[..., 1] * _LUMA[1] + rgb[..., 2] * _LUMA[2]
        if rgb.dtype in (np.uint8, np.uint16):
            luma = np.clip(np.rint(luma), 0, np.iinfo(rgb.dtype).max).astype(rgb.dtype)
        return luma, channel
    raise ImageReadError(f"{where}: unknown channel {channel!r}; use one of {', '.join(CHANNELS)}")


def _read_pillow(p: Path, channel: str | None, max_pixels: int | None) -> tuple[np.ndarray, str | None]:
    """(frame, channel tag) of a file Pillow reads: grayscale (1, L, I;16, I, F), palette, RGB(A)."""
    import warnings

    from PIL import Image

    with warnings.catch_warnings():
        # Pillow's own bomb warning: the limit that counts here is ours, checked just below.
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            image = Image.open(p)
        except Image.DecompressionBombError as exc:
            raise ImageReadError(f"{p}: {' '.join(str(exc).split())}") from None
    with image:
        _check_pixels(str(p), (image.height, image.width), max_pixels)  # header only: not decoded yet
        mode = image.mode
        if mode in ("L", "1", "LA"):
            return np.asarray(image.convert("L"), dtype=np.uint8).copy(), None
        if mode.startswith("I;16") or mode in ("I", "F"):
            arr = np.asarray(image)
            if mode == "I" and arr.dtype != np.uint16:
                if arr.min() < 0 or arr.max() > 65535:
                    raise ImageReadError(f"{p}: holds values outside 0..65535")
                arr = arr.astype(np.uint16)
            return arr.copy(), None
        rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)  # P, PA, RGB, RGBA, CMYK, YCbCr, ...
    return _pick_channel(rgb, channel, str(p))


def _read_tiff(p: Path, channel: str | None, max_pixels: int | None) -> list:
    import warnings

    import tifffile

    out = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with tifffile.TiffFile(p) as tif:
            pages = list(tif.pages)
            for i, page in enumerate(pages):
                where = f"{p} page {i}" if len(pages) > 1 else str(p)
                _check_pixels(where, page.shape, max_pixels)  # from the tags: nothing decoded yet
                arr = np.squeeze(page.asarray())
                tag = None
                if int(page.samplesperpixel) > 1:
                    if (
                        arr.ndim == 3
                        and arr.shape[0] == page.samplesperpixel
                        and arr.shape[-1] != arr.shape[0]
                    ):
                        arr = np.moveaxis(arr, 0, -1)  # planar (C, H, W) -> (H, W, C)
                    if arr.ndim != 3 or arr.shape[-1] < 3:
                        raise ImageReadError(
                            f"{where}: {page.samplesperpixel} samples per pixel, not gray or RGB"
                        )
                    arr, tag = _pick_channel(arr, channel, where)
                label = p.name if len(pages) == 1 else f"{p.name}#{i}"
                label = label if tag is None else f"{label}[{tag}]"
                bits = int(page.bitspersample) if arr.dtype.kind == "u" else None
                out.append((label, _plain_frame(arr, where), bits))
    for w in caught[:1]:  # tifffile's own warnings (odd tags): one line naming the file
        warnings.warn(f"{p}: {' '.join(str(w.message).split())[:200]}", stacklevel=4)
    return out


def _read_exr(p: Path, channel: str | None, max_pixels: int | None) -> tuple[np.ndarray, str | None]:
    import OpenEXR

    header = OpenEXR.File(str(p), header_only=True).header()
    box = header.get("dataWindow")
    if box is not None:
        (x0, y0), (x1, y1) = (tuple(int(v) for v in corner) for corner in box)
        _check_pixels(str(p), (y1 - y0 + 1, x1 - x0 + 1), max_pixels)
    from bench.fileio import read_exr  # here: fileio re-exports this module's names

    channels = read_exr(p)
    if not channels:
        raise ImageReadError(f"{p}: no channels")
    if channel == "gray" and "gray" not in channels and all(c in channels for c in "RGB"):
        rgb = np.stack([np.asarray(channels[c], dtype=np.float64) for c in "RGB"], axis=-1)
        return _pick_channel(rgb, "gray", str(p))
    pick = channel if channel is not None else next(iter(channels))
    if pick not in channels:
        raise ImageReadError(f"{p}: no channel {pick!r}; it has {', '.join(channels)}")
    return np.asarray(channels[pick]), (None if channel is None else pick)


def _read_npy(p: Path, channel: str | None, max_pixels: int | None) -> list:
    arr = np.load(p, mmap_mode="r", allow_pickle=False)  # the header only, until sliced
    name = p.name
    if arr.ndim == 3 and arr.shape[-1] in (3, 4) and channel is not None:
        _check_pixels(str(p), arr.shape, max_pixels)
        frame, tag = _pick_channel(np.asarray(arr), channel, str(p))
        bits = 8 * frame.dtype.itemsize if frame.dtype in (np.uint8, np.uint16) else None
        return [(f"{name}[{tag}]", _plain_frame(frame, str(p)), bits)]
    bits = 8 * arr.dtype.itemsize if arr.dtype in (np.uint8, np.uint16) else None
    if arr.ndim == 3:
        _check_pixels(str(p), arr.shape[1:], max_pixels)
        return [(f"{name}#{k}", _plain_frame(np.array(a), f"{p}[{k}]"), bits) for k, a in enumerate(arr)]
    _check_pixels(str(p), arr.shape, max_pixels)
    return [(name, _plain_frame(np.array(arr), str(p)), bits)]


def check_bits(frame: np.ndarray, bits: int | None, where: str) -> int:
    """Count the pixels above ``2**bits - 1`` and warn (one line naming the file) when there are any.

    ``--bits 12`` on a 12-bit stream left-shifted into 16 bits reads as clipped everywhere; the
    warning says so instead of a silent wrong full scale. Returns the count (0 for float frames).
    """
    import warnings

    if bits is None or not np.issubdtype(np.asarray(frame).dtype, np.integer):
        return 0
    top = 2 ** int(bits) - 1
    over = int(np.count_nonzero(np.asarray(frame) > top))
    if over:
        warnings.warn(
            f"{where}: {over} pixel(s) above {top}, the largest {int(bits)}-bit value: check --bits "
            "(data shifted into the high bits reads as clipped)",
            UserWarning,
            stacklevel=3,
        )
    return over


def read_frames(
    path: str | os.PathLike,
    *,
    channel: str | None = None,
    bits: int | None = None,
    max_pixels: int | None = None,
) -> list[tuple[str, np.ndarray, int | None]]:
    """Read the frames of one camera image file.

    Formats: whatever Pillow reads (PNG 8/16-bit, JPEG, BMP, GIF, WebP, PNM, TGA; grayscale,
    palette, RGB and RGBA); TIFF (tifffile: 8/16-bit, 12 bits stored in 16, multi-page stacks,
    one frame per page, grayscale or RGB); OpenEXR (``channel``, default the first channel);
    NPY ((H, W), a (N, H, W) stack, or (H, W, 3|4) colour with ``channel``).

    Parameters
    ----------
    channel : {"R", "G", "B", "gray"} or None
        What a colour image's frame is: one colour channel or the BT.601 luma (a red laser on a
        colour camera: ``R``). A colour image whose R, G and B are equal needs none; any other
        colour image without one is refused. For EXR, a channel name of the file.
    bits : int, optional
        Significant bits per pixel the caller will assume: pixels above ``2**bits - 1`` are
        counted and warned about (:func:`check_bits`).
    max_pixels : int, optional
        Largest frame decoded (default :data:`MAX_PIXELS`), checked from the header.

    Returns
    -------
    list of (label, frame, bits)
        ``label``: the file name, with ``#page`` for the pages of a stack and ``[channel]`` for a
        chosen channel; ``frame``: (H, W) uint8, uint16 or float; ``bits``: significant bits per
        pixel where the file says so (TIFF BitsPerSample, the dtype for PNG and integer NPY),
        None for float data.

    Raises
    ------
    ImageReadError
        Unreadable, wrong kind of content, too many pixels, NaN or infinite float pixels, or an
        unknown ending; the message names the file.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    name = p.name
    channel = _check_channel(channel)
    if not p.is_file():
        raise ImageReadError(f"{p}: no such image file")
    try:
        if suffix in PILLOW_SUFFIXES:
            frame, tag = _read_pillow(p, channel, max_pixels)
            bits_in = 8 * frame.dtype.itemsize if frame.dtype in (np.uint8, np.uint16) else None
            out = [(name if tag is None else f"{name}[{tag}]", _plain_frame(frame, str(p)), bits_in)]
        elif suffix in (".tif", ".tiff"):
            out = _read_tiff(p, channel, max_pixels)
        elif suffix == ".exr":
            frame, tag = _read_exr(p, channel, max_pixels)
            out = [(name if tag is None else f"{name}[{tag}]", _plain_frame(frame, str(p)), None)]
        elif suffix == ".npy":
            out = _read_npy(p, channel, max_pixels)
        else:
            out = None
    except ImageReadError:
        raise
    except MemoryError:
        raise ImageReadError(f"{p}: too large to read into memory") from None
    except Exception as exc:  # Pillow, tifffile, OpenEXR and numpy each fail their own way
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ImageReadError(f"{p}: not a readable {suffix[1:].upper()} image ({text})") from None
    if out is None:
        raise ImageReadError(
            f"{p}: unknown image type {suffix or '(no ending)'}; known: {', '.join(IMAGE_SUFFIXES)}"
        )
    for label, frame, _ in out:
        where = f"{p}" + (label[len(name) :] if label.startswith(name) else "")
        if frame.dtype.kind == "f" and not np.isfinite(frame).all():
            # Refused here, naming the file: an extractor would only say "image has NaN pixels".
            bad = int(np.count_nonzero(~np.isfinite(frame)))
            raise ImageReadError(f"{where}: {bad} pixel(s) are NaN or infinite; counts must be finite")
        check_bits(frame, bits, where)
    return out

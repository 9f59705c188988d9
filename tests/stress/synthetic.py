"""Synthetic laser-line frames for the property and contract tests (numpy only).

``line_frame`` draws a pixel-integrated Gaussian line (row coordinates: pixel centres at integers)
on a constant background, optionally with Gaussian noise, and converts it to the requested dtype
(rounded and clipped for integer images).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.special import erf

DTYPES = ("uint8", "uint16", "float32")
#: Full scale of each dtype for the synthetic lines (float32 images use the uint16 range).
FULL_SCALE = {"uint8": 255.0, "uint16": 65535.0, "float32": 65535.0}


@dataclasses.dataclass(frozen=True)
class LineSpec:
    """Parameters of one synthetic frame.

    Attributes
    ----------
    height, width : int
        Frame size, px.
    centre : float
        Line row at the middle column, px.
    slope : float
        Row change per column (px/px); keeps every column's line distinct.
    sigma : float
        Gaussian std across the line, px.
    amplitude, background : float
        Peak height above background and background level, in units of the dtype's full scale
        fraction (0..1).
    noise : float
        Noise std as a fraction of the amplitude (0 = noise-free).
    dtype : str
        One of ``DTYPES``.
    seed : int
        Noise seed.
    """

    height: int
    width: int
    centre: float
    slope: float
    sigma: float
    amplitude: float
    background: float
    noise: float
    dtype: str
    seed: int = 0

    def centres(self) -> np.ndarray:
        """(W,) float64 true line row per column."""
        return self.centre + self.slope * (np.arange(self.width) - (self.width - 1) / 2)


def gaussian_profile(rows: np.ndarray, centres: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W) float64 mean of a unit-peak Gaussian over each pixel's row extent."""
    r = np.asarray(rows, dtype=np.float64)[:, None]
    c = np.asarray(centres, dtype=np.float64)[None, :]
    s = sigma * np.sqrt(2.0)
    return np.sqrt(np.pi / 2.0) * sigma * (erf((r + 0.5 - c) / s) - erf((r - 0.5 - c) / s))


def line_frame(spec: LineSpec) -> tuple[np.ndarray, float]:
    """The frame of ``spec`` and its background value (in the frame's units).

    Returns
    -------
    frame : (H, W) uint8, uint16 or float32
    background : float
        The exact background value (what padding rows must hold).
    """
    scale = FULL_SCALE[spec.dtype]
    amp = spec.amplitude * scale
    bg = spec.background * scale
    img = bg + amp * gaussian_profile(np.arange(spec.height), spec.centres(), spec.sigma)
    if spec.noise > 0:
        img = img + np.random.default_rng(spec.seed).normal(0.0, spec.noise * amp, img.shape)
    if spec.dtype == "float32":
        return img.astype(np.float32), float(np.float32(bg))
    bg_int = float(np.clip(np.rint(bg), 0, scale))
    return np.clip(np.rint(img), 0, scale).astype(spec.dtype), bg_int


def shift_rows(frame: np.ndarray, k: int, fill: float) -> np.ndarray:
    """Move the content down by ``k`` rows (up for k < 0), padding with ``fill`` (no wrap)."""
    out = np.full_like(frame, fill)
    h = frame.shape[0]
    if k >= 0:
        out[k:] = frame[: h - k]
    else:
        out[: h + k] = frame[-k:]
    return out

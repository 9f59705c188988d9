"""Image (col, row) <-> laser-plane (x, height) mapping.

For chief rays through a thin lens, the tilted sensor plane and the laser plane are related by a
central projection through the lens centre, i.e. a planar homography. Any extracted row therefore
converts to a height in mm with one 3x3 matrix. Image coordinates use pixel centres at integers.

``H`` maps homogeneous image points ``(col, row, 1)`` to homogeneous laser-plane points
``(x_mm, height_mm, 1)``; ``x_mm`` runs along the laser line (world x), ``height_mm`` is the height
above the belt top measured in world z.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Homography between the image and the laser plane.

    Attributes
    ----------
    H : (3, 3) float64
        Image (col, row, 1) -> laser plane (x_mm, height_mm, 1), up to scale.
    """

    H: np.ndarray

    def __post_init__(self):
        H = np.asarray(self.H, dtype=np.float64)
        if H.shape != (3, 3) or not np.isfinite(H).all():
            raise ValueError(f"calibration homography must be a finite 3x3 matrix, got {H.shape}")
        object.__setattr__(self, "H", H)

    @staticmethod
    def _apply(M: np.ndarray, a, b) -> tuple[np.ndarray, np.ndarray]:
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        w = M[2, 0] * a + M[2, 1] * b + M[2, 2]
        return (M[0, 0] * a + M[0, 1] * b + M[0, 2]) / w, (M[1, 0] * a + M[1, 1] * b + M[1, 2]) / w

    def to_plane(self, cols, rows) -> tuple[np.ndarray, np.ndarray]:
        """(col, row) px -> (x_mm, height_mm); NaN rows give NaN."""
        return self._apply(self.H, cols, rows)

    def height_mm(self, cols, rows) -> np.ndarray:
        """Height above the belt (mm) of image points; NaN stays NaN."""
        return self.to_plane(cols, rows)[1]

    def to_image(self, x_mm, height_mm) -> tuple[np.ndarray, np.ndarray]:
        """(x_mm, height_mm) on the laser plane -> (col, row) px."""
        return self._apply(np.linalg.inv(self.H), x_mm, height_mm)

    @classmethod
    def fit(cls, cols, rows, x_mm, height_mm) -> Calibration:
        """Least-squares (normalised DLT) homography from >= 4 point pairs."""
        src = np.column_stack([np.ravel(cols), np.ravel(rows)]).astype(np.float64)
        dst = np.column_stack([np.ravel(x_mm), np.ravel(height_mm)]).astype(np.float64)
        if len(src) < 4:
            raise ValueError(f"a homography needs >= 4 point pairs, got {len(src)}")

        def normaliser(p):
            c = p.mean(axis=0)
            s = np.sqrt(2) / max(np.mean(np.linalg.norm(p - c, axis=1)), 1e-12)
            return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])

        Ts, Td = normaliser(src), normaliser(dst)
        ps = (Ts @ np.column_stack([src, np.ones(len(src))]).T).T
        pd = (Td @ np.column_stack([dst, np.ones(len(dst))]).T).T
        rows_a = []
        for (x, y, _), (u, v, _) in zip(ps, pd, strict=True):
            rows_a.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
            rows_a.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
        _, _, vt = np.linalg.svd(np.asarray(rows_a))
        Hn = vt[-1].reshape(3, 3)
        H = np.linalg.inv(Td) @ Hn @ Ts
        return cls(H / H[2, 2])

    @classmethod
    def linear(cls, col0: float, mm_per_col: float, row0: float, px_per_mm: float) -> Calibration:
        """Affine calibration: x = (col - col0) * mm_per_col, height = (row0 - row) / px_per_mm."""
        return cls(
            np.array([[mm_per_col, 0, -col0 * mm_per_col], [0, -1 / px_per_mm, row0 / px_per_mm], [0, 0, 1]])
        )

    def to_json(self) -> dict:
        return {"type": "homography", "maps": "image(col,row) -> plane(x_mm,height_mm)", "H": self.H.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> Calibration:
        return cls(np.asarray(data["H"], dtype=np.float64))

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        with open(path) as f:
            return cls.from_json(json.load(f))

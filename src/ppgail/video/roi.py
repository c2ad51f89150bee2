"""Arena region of interest: detections outside the tank are dropped (thesis §3.2.1).

Config (``detector.roi``): ``null`` (whole frame), a rectangle ``[x0, y0, x1, y1]`` or a
polygon ``[[x, y], ...]`` (>= 3 vertices), in pixels. Every vertex must lie inside the frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class RoiError(ValueError):
    """A region of interest that cannot be used; the message names the problem."""


class Roi:
    """A polygon in pixel coordinates; ``contains(x, y)`` is vectorised."""

    def __init__(self, vertices: np.ndarray, width: int, height: int):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.width, self.height = int(width), int(height)

    @classmethod
    def from_cfg(cls, spec, width: int, height: int, where: str = "detector.roi") -> Roi:
        """Parse and validate ``spec`` against a ``width`` x ``height`` frame."""
        if spec is None:
            return cls(np.array([[0, 0], [width, 0], [width, height], [0, height]]), width, height)
        try:
            raw = [list(p) if isinstance(p, Sequence) and not isinstance(p, str) else p
                   for p in list(spec)]
        except TypeError as e:
            raise RoiError(f"{where}: expected [x0, y0, x1, y1] or [[x, y], ...], got {spec!r}") from e
        if len(raw) == 4 and all(np.isscalar(v) for v in raw):
            x0, y0, x1, y1 = (float(v) for v in raw)
            if not (x1 > x0 and y1 > y0):
                raise RoiError(f"{where}: rectangle [x0, y0, x1, y1] needs x1 > x0 and y1 > y0, "
                               f"got {[x0, y0, x1, y1]}")
            verts = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        else:
            try:
                verts = np.array(raw, dtype=np.float64)
            except (TypeError, ValueError) as e:
                raise RoiError(f"{where}: polygon must be [[x, y], ...], got {spec!r}") from e
            if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3:
                raise RoiError(f"{where}: polygon needs >= 3 [x, y] vertices, got {spec!r}")
        if not np.isfinite(verts).all():
            raise RoiError(f"{where}: vertices must be finite numbers, got {spec!r}")
        out = (verts[:, 0] < 0) | (verts[:, 0] > width) | (verts[:, 1] < 0) | (verts[:, 1] > height)
        if out.any():
            v = verts[out][0].tolist()
            raise RoiError(f"{where}: vertex {v} lies outside the {width}x{height} frame; the region "
                           f"of interest must be inside the frame (0 <= x <= {width}, 0 <= y <= {height})")
        area = 0.5 * abs(np.dot(verts[:, 0], np.roll(verts[:, 1], -1))
                         - np.dot(verts[:, 1], np.roll(verts[:, 0], -1)))
        if area < 1.0:
            raise RoiError(f"{where}: the region of interest has no area: {spec!r}")
        return cls(verts, width, height)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Even-odd point-in-polygon test for arrays of points (boundary counts as inside)."""
        x = np.asarray(x, dtype=np.float64)[..., None]
        y = np.asarray(y, dtype=np.float64)[..., None]
        xa, ya = self.vertices[:, 0], self.vertices[:, 1]
        xb, yb = np.roll(xa, -1), np.roll(ya, -1)
        straddle = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside = (straddle & (x < xc)).sum(-1) % 2 == 1
        x0, y0 = self.vertices.min(0)
        x1, y1 = self.vertices.max(0)
        if len(self.vertices) == 4 and self.is_rectangle:
            return ((x[..., 0] >= x0) & (x[..., 0] <= x1) & (y[..., 0] >= y0) & (y[..., 0] <= y1))
        return inside

    @property
    def is_rectangle(self) -> bool:
        v = self.vertices
        return len(v) == 4 and len(np.unique(v[:, 0])) == 2 and len(np.unique(v[:, 1])) == 2

    def to_list(self) -> list[list[float]]:
        return self.vertices.tolist()

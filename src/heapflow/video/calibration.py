"""Camera calibration: pixel scale, origin, tilt and the region of interest.

Image coordinates are (column, row) in pixels with the row counted down from the top of the
image, pixel centres at integer values. Heap coordinates are the paper's (x, z) in metres:
x horizontal from the left wall, z up from the bottom (docs/contracts.md). The mapping is

    u = (column - column0) * s,   v = (row0 - row) * s
    x = u cos(theta) + v sin(theta),   z = -u sin(theta) + v cos(theta)

with ``s`` the scale (m/px), ``(column0, row0)`` the pixel of the heap's bottom-left corner
(x = 0, z = 0) and ``theta`` the tilt: the angle (degrees, counter-clockwise with z up) at
which a truly horizontal line appears in the image. Tilt is corrected on the detected
surface points, not by rotating every frame, so it costs nothing per pixel.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import HeapflowError
from ..units import parse_quantity


@dataclass(frozen=True)
class ROI:
    """A rectangle of the image, half-open: columns ``[col0, col1)``, rows ``[row0, row1)``
    (pixels)."""

    col0: int
    row0: int
    col1: int
    row1: int

    @property
    def width(self) -> int:
        return self.col1 - self.col0

    @property
    def height(self) -> int:
        return self.row1 - self.row0

    def check(self, width: int, height: int, source: str = "image") -> ROI:
        """Raise a one-line error unless the ROI lies inside a ``width x height`` image."""
        if self.col1 <= self.col0 or self.row1 <= self.row0:
            raise HeapflowError(
                f"roi: {self.text()} is empty (need col0 < col1 and row0 < row1) for {source}"
            )
        if self.col0 < 0 or self.row0 < 0 or self.col1 > width or self.row1 > height:
            raise HeapflowError(
                f"roi: {self.text()} is outside the {width}x{height} image of {source}"
            )
        if self.height < 8:
            raise HeapflowError(f"roi: {self.text()} is less than 8 rows tall in {source}")
        return self

    def text(self) -> str:
        return f"{self.col0},{self.row0},{self.col1},{self.row1}"

    @classmethod
    def full(cls, width: int, height: int) -> ROI:
        return cls(0, 0, int(width), int(height))

    @classmethod
    def parse(cls, text: str) -> ROI:
        """Parse ``"COL0,ROW0,COL1,ROW1"`` (pixels)."""
        vals = _numbers(text, 4, "roi")
        if any(v != int(v) for v in vals):
            raise HeapflowError(f"roi: {text!r} must be whole pixels COL0,ROW0,COL1,ROW1")
        return cls(*(int(v) for v in vals))


@dataclass(frozen=True)
class Calibration:
    """Pixel-to-heap mapping. ``scale`` in m/px, ``origin`` the (column, row) pixel of
    x = 0, z = 0, ``tilt`` in degrees (see the module docstring)."""

    scale: float
    origin: tuple[float, float]
    tilt: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise HeapflowError(f"scale: must be a positive length per pixel, got {self.scale}")
        if not all(math.isfinite(v) for v in self.origin):
            raise HeapflowError(f"origin: must be finite pixel coordinates, got {self.origin}")
        if not (math.isfinite(self.tilt) and abs(self.tilt) < 45):
            raise HeapflowError(f"tilt: must be within +-45 degrees, got {self.tilt}")

    def to_heap(self, col, row):
        """Pixel (column, row) -> heap (x, z) in metres (arrays broadcast)."""
        u = (np.asarray(col, dtype=float) - self.origin[0]) * self.scale
        v = (self.origin[1] - np.asarray(row, dtype=float)) * self.scale
        c, s = math.cos(math.radians(self.tilt)), math.sin(math.radians(self.tilt))
        return u * c + v * s, -u * s + v * c

    def to_pixel(self, x, z):
        """Heap (x, z) in metres -> pixel (column, row)."""
        x = np.asarray(x, dtype=float)
        z = np.asarray(z, dtype=float)
        c, s = math.cos(math.radians(self.tilt)), math.sin(math.radians(self.tilt))
        u = x * c - z * s
        v = x * s + z * c
        return self.origin[0] + u / self.scale, self.origin[1] - v / self.scale

    def check(self, width: int, height: int, source: str = "image") -> Calibration:
        """Raise a one-line error unless the origin lies inside (or on the edge of) the
        image and the scale gives an image at least a few millimetres wide."""
        c0, r0 = self.origin
        if not (-0.5 <= c0 <= width - 0.5 and -0.5 <= r0 <= height - 0.5):
            raise HeapflowError(
                f"origin: {c0:g},{r0:g} is outside the {width}x{height} image of {source}"
            )
        if self.scale * max(width, height) > 100.0:
            raise HeapflowError(
                f"scale: {self.scale:g} m/px makes the {width}x{height} image of {source} "
                f"{self.scale * max(width, height):.3g} m across (check the units)"
            )
        return self


def scale_from_points(p1, p2, distance: float) -> float:
    """Scale (m/px) from two image points (column, row) a known ``distance`` (m) apart."""
    d_px = math.hypot(float(p2[0]) - float(p1[0]), float(p2[1]) - float(p1[1]))
    if d_px <= 0:
        raise HeapflowError("points: the two calibration points coincide")
    if not distance > 0:
        raise HeapflowError(f"distance: must be positive, got {distance}")
    return float(distance) / d_px


def scale_from_width(n_pixels: float, width: float) -> float:
    """Scale (m/px) from a known ``width`` (m) that spans ``n_pixels`` in the image (e.g.
    the heap width W between the two walls)."""
    if not n_pixels > 0:
        raise HeapflowError(f"known width: pixel span must be positive, got {n_pixels}")
    if not width > 0:
        raise HeapflowError(f"known width: must be positive, got {width}")
    return float(width) / float(n_pixels)


def tilt_from_points(p1, p2) -> float:
    """Tilt (degrees) from two image points (column, row) on a line that is horizontal in
    the heap, e.g. the bottom wall: the angle at which that line appears (z up)."""
    dc = float(p2[0]) - float(p1[0])
    dr = float(p2[1]) - float(p1[1])
    if dc == 0 and dr == 0:
        raise HeapflowError("level: the two levelling points coincide")
    if dc < 0:
        dc, dr = -dc, -dr
    return math.degrees(math.atan2(-dr, dc))


def parse_scale(text: str | float) -> float:
    """Parse a scale such as ``"0.7mm/px"``, ``"0.7 mm/pixel"`` or a bare number (m/px)."""
    return parse_quantity(text, "scale", key="scale")


def parse_point(text: str, key: str) -> tuple[float, float]:
    """Parse ``"COL,ROW"`` (pixels)."""
    a, b = _numbers(text, 2, key)
    return a, b


def parse_points(text: str, key: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """Parse ``"COL1,ROW1,COL2,ROW2"`` (pixels) into two points."""
    a, b, c, d = _numbers(text, 4, key)
    return (a, b), (c, d)


def check_point(p, width: int, height: int, key: str, source: str) -> None:
    """A calibration point must lie inside the image."""
    if not (-0.5 <= p[0] <= width - 0.5 and -0.5 <= p[1] <= height - 0.5):
        raise HeapflowError(
            f"{key}: point {p[0]:g},{p[1]:g} is outside the {width}x{height} image of {source}"
        )


def _numbers(text: str, n: int, key: str) -> list[float]:
    parts = [p for p in re.split(r"[,\s]+", str(text).strip()) if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise HeapflowError(f"{key}: {text!r} is not {n} comma-separated numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise HeapflowError(f"{key}: {text!r} is not {n} comma-separated numbers")
    return vals

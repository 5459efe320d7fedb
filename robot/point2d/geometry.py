"""The 2D task's shapes: axis-aligned rectangles (the obstacles) and the region box."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.tasks.geometry import box_signed_distance

__all__ = ["Rectangle", "Region"]

_Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned rectangle ``{x : |x - c|_i <= h_i}``.

    Attributes:
        center: ``c``, the centre.
        half_size: ``h``, positive half extents along x and y.
    """

    center: _Vec2
    half_size: _Vec2

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        """Exact Euclidean signed distance, negative inside (:func:`box_signed_distance`).

        Args:
            x: ``(N, 2)`` points.

        Returns:
            ``(N,)`` signed distances.
        """
        return box_signed_distance(x, np.asarray([self.center]), np.asarray([self.half_size]))[:, 0]

    def inflated(self, margin: float) -> Rectangle:
        """The rectangle grown by ``margin`` on every side (a box, not a rounded box)."""
        h = self.half_size
        return Rectangle(self.center, (h[0] + margin, h[1] + margin))

    def corners(self) -> np.ndarray:
        """``(4, 2)`` corners, counter-clockwise from the lower left."""
        c, h = np.asarray(self.center), np.asarray(self.half_size)
        return c + h * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


@dataclass(frozen=True)
class Region:
    """The box ``[low, high]`` where the policy must generalise (also the query space)."""

    low: _Vec2
    high: _Vec2

    def contains(self, x: np.ndarray) -> np.ndarray:
        """``(N,)`` mask of the points of ``x`` ``(N, 2)`` inside the closed box."""
        return np.all((x >= np.asarray(self.low)) & (x <= np.asarray(self.high)), axis=-1)

    @property
    def area(self) -> float:
        return float(np.prod(np.subtract(self.high, self.low)))

"""A timed joint path through knots (trapezoidal speed profile along the ∞-norm arc length) and its dense samples."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["JointPath", "densify"]


@dataclass(frozen=True, eq=False)
class JointPath:
    """A joint path through knots, timed with a trapezoidal speed profile.

    With ``s`` the arc length ``Σ ‖q_{k+1} − q_k‖_∞`` (so ``‖dq/ds‖_∞ ≤ 1``),
    ``ṡ`` rises at ``accel`` to ``speed``, cruises and falls back to zero at
    the last knot; every joint speed stays ``≤ speed``.

    Attributes:
        knots: ``(K, 7)`` joint knots, the first the start and the last the goal.
        speed: peak joint speed (rad/s).
        accel: path acceleration (rad/s²).
        side: the box side entered through.
        insertion_start: index of the first knot of the straight insertion.
        info: planner statistics (JSON-serialisable).
    """

    knots: np.ndarray
    speed: float
    accel: float
    side: str
    insertion_start: int
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        knots = np.array(self.knots, dtype=float)
        keep = np.concatenate([[True], np.abs(np.diff(knots, axis=0)).max(axis=1) > 1e-12])
        knots = knots[keep]  # no zero-length segments
        knots.setflags(write=False)
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "insertion_start", int(np.cumsum(keep)[self.insertion_start] - 1))
        arc = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(knots, axis=0)).max(axis=1))])
        arc.setflags(write=False)
        object.__setattr__(self, "_arc", arc)

    @property
    def length(self) -> float:
        """Arc length ``L`` (rad)."""
        return float(self._arc[-1])

    @property
    def duration(self) -> float:
        """Time to traverse the path (s)."""
        L, v, a = self.length, self.speed, self.accel
        if L <= v * v / a:
            return 2.0 * math.sqrt(L / a)
        return L / v + v / a

    def arc_at(self, t: np.ndarray | float) -> np.ndarray:
        """Arc length reached at times ``t`` (clamped to ``[0, duration]``)."""
        L, a = self.length, self.accel
        T = self.duration
        v = min(self.speed, math.sqrt(L * a))  # peak speed (triangular profile for short paths)
        ta = v / a
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        s = np.where(t < ta, 0.5 * a * t**2, 0.5 * a * ta**2 + v * (t - ta))
        return np.where(t > T - ta, L - 0.5 * a * (T - t) ** 2, s)

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """The reference configuration(s) at time(s) ``t``: ``(7,)`` or ``(n, 7)``."""
        s = self.arc_at(t)
        return np.stack([np.interp(s, self._arc, self.knots[:, j]) for j in range(7)], axis=-1)

    def samples(self, resolution: float) -> np.ndarray:
        """``(n, 7)`` configurations along the path, at most ``resolution`` apart (∞-norm)."""
        return densify(self.knots, resolution)


def densify(knots: np.ndarray, resolution: float) -> np.ndarray:
    """``(n, 7)`` points on the polyline ``knots``, consecutive ones ≤ ``resolution`` apart (∞-norm)."""
    out = [knots[:1]]
    for a, b in zip(knots[:-1], knots[1:]):
        n = max(1, math.ceil(float(np.abs(b - a).max()) / resolution))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)

"""A task's region of interest: where the policy must work, as a union of boxes in named coordinates.

The paper's ``p_sim`` is "a region of space where we want to improve our
model". One declaration in the task file serves all three users: the query
prior ``p_sim`` (:class:`planner.terms.RegionPrior` on the same boxes), the
random strategy's starts and the held-out starts (both drawn uniformly from
it, each with its own generator)::

    [[region_of_interest]]            # one table per box
    name = "beside the right side"    # optional
    low  = [0.32, -0.50, 0.33, 1.0]   # one number per coordinate
    high = [0.88, -0.26, 0.70, 2.1]

A box is drawn with probability proportional to its volume, then a point
uniformly inside it, so the draw is uniform on the union (boxes are expected
not to overlap; overlaps are counted twice).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from models.errors import InvalidInputError

__all__ = ["RegionOfInterest", "parse_region_of_interest"]


@dataclass(frozen=True)
class RegionOfInterest:
    """Boxes ``[low_b, high_b]`` in the coordinates ``names``.

    Attributes:
        names: the coordinates' names (e.g. ``("cup_x", "cup_y", "cup_z", "cup_yaw")``).
        low, high: ``(B, D)`` corners, ``high > low``.
        labels: ``(B,)`` box names (may be empty strings).
    """

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        low = np.array(self.low, dtype=float, ndmin=2)
        high = np.array(self.high, dtype=float, ndmin=2)
        if low.shape != high.shape or low.shape[1] != len(self.names) or len(low) == 0:
            raise InvalidInputError(
                f"region of interest: low and high must both be (B, {len(self.names)}), got {low.shape} and {high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise InvalidInputError("region of interest: every box needs finite corners with high > low")
        low.setflags(write=False)
        high.setflags(write=False)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        labels = tuple(self.labels) or ("",) * len(low)
        if len(labels) != len(low):
            raise InvalidInputError(f"region of interest: {len(labels)} labels for {len(low)} boxes")
        object.__setattr__(self, "labels", labels)

    @property
    def n_boxes(self) -> int:
        return int(len(self.low))

    @property
    def volumes(self) -> np.ndarray:
        return np.prod(self.high - self.low, axis=1)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``(n, D)`` points uniform on the union (box ∝ volume, then uniform in it)."""
        p = self.volumes / self.volumes.sum()
        box = rng.choice(self.n_boxes, size=int(n), p=p)
        return rng.uniform(self.low[box], self.high[box])

    def contains(self, X, tol: float = 0.0) -> np.ndarray:
        """``(N,)`` whether each row of ``X (N, D)`` lies in some box (grown by ``tol``)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        inside = (X[:, None, :] >= self.low[None] - tol) & (X[:, None, :] <= self.high[None] + tol)
        return inside.all(axis=2).any(axis=1)

    def to_list(self) -> list[dict]:
        out = []
        for label, lo, hi in zip(self.labels, self.low, self.high):
            entry: dict[str, Any] = {"low": lo.tolist(), "high": hi.tolist()}
            if label:
                entry["name"] = label
            out.append(entry)
        return out


def parse_region_of_interest(parser, data: Any, names: tuple[str, ...], key: str = "region_of_interest") -> RegionOfInterest:
    """Validate the ``[[region_of_interest]]`` tables with a task parser (errors name the key)."""
    if not isinstance(data, list) or not data:
        raise parser.fail(f"{key} must be a non-empty array of tables with low and high")
    lows, highs, labels = [], [], []
    for i, item in enumerate(data):
        k = f"{key}[{i}]"
        t = parser.table(item, k, {"name", "low", "high"}, {"low", "high"})
        lo = parser.vector(t["low"], f"{k}.low", len(names))
        hi = parser.vector(t["high"], f"{k}.high", len(names))
        for j, nm in enumerate(names):
            if not hi[j] > lo[j]:
                raise parser.fail(f"{k}: {nm} range [{lo[j]}, {hi[j]}] is empty (high must exceed low)")
        label = t.get("name", "")
        if not isinstance(label, str):
            raise parser.fail(f"{k}.name must be a string, got {label!r}")
        lows.append(lo)
        highs.append(hi)
        labels.append(label)
    return RegionOfInterest(tuple(names), np.array(lows), np.array(highs), tuple(labels))

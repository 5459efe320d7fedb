r"""Oriented bounding boxes and their batched overlap test (the broad phase of a collision check).

A box is a centre ``c``, orthonormal axes ``A = [a_1 a_2 a_3]`` (columns) and
half extents ``e``: the set ``{c + A s : |s_i| ≤ e_i}``. Two boxes are
disjoint iff some axis ``L`` separates their projections (the separating
axis theorem; Gottschalk, Lin & Manocha, *OBBTree*, 1996): with
``R = A_1ᵀ A_2`` and ``t = A_1ᵀ (c_2 − c_1)``, the 15 candidates are

.. math::
    L = a_{1,i}:\quad |t_i| > e_{1,i} + \textstyle\sum_k e_{2,k} |R_{ik}|, \\
    L = a_{2,k}:\quad |(R^\top t)_k| > \textstyle\sum_i e_{1,i} |R_{ik}| + e_{2,k}, \\
    L = a_{1,i} \times a_{2,k}:\quad |t_{i_2} R_{i_1 k} − t_{i_1} R_{i_2 k}| >
        e_{1,i_1} |R_{i_2 k}| + e_{1,i_2} |R_{i_1 k}| + e_{2,k_1} |R_{i k_2}| + e_{2,k_2} |R_{i k_1}|

(``i_1, i_2`` and ``k_1, k_2`` the other two indices, cyclically). The test
is exact for boxes: it never calls two intersecting boxes disjoint, and calls
two disjoint ones overlapping only within ``ε`` (added to ``|R|`` against
round-off, as in OBBTree) — which a broad phase may do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.errors import InvalidInputError

__all__ = ["OrientedBox", "boxes_overlap"]

#: Added to ``|R|`` in the separating-axis test (near-parallel edges give a degenerate cross axis).
_EPS = 1e-9
_CYCLE = ((1, 2), (2, 0), (0, 1))


@dataclass(frozen=True)
class OrientedBox:
    """A box ``{centre + axes @ s : |s| ≤ half}`` in some frame.

    Attributes:
        centre: ``(3,)``.
        axes: ``(3, 3)`` orthonormal, the box's axes as columns.
        half: ``(3,)`` half extents (≥ 0).
    """

    centre: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (("centre", (3,)), ("axes", (3, 3)), ("half", (3,))):
            a = np.array(getattr(self, name), dtype=float, copy=True)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise InvalidInputError(f"OrientedBox.{name} must be a finite {shape} array, got shape {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.half < 0) or not np.allclose(self.axes.T @ self.axes, np.eye(3), atol=1e-9):
            raise InvalidInputError("OrientedBox: axes must be orthonormal and half extents >= 0")

    @classmethod
    def around(cls, points) -> OrientedBox:
        """The smaller (by volume) of the axis-aligned box and the principal-axes box containing ``points`` ``(n, 3)``."""
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.all(np.isfinite(P)):
            raise InvalidInputError(f"OrientedBox.around: points must be a finite (n, 3) array, got shape {P.shape}")
        _, _, Vt = np.linalg.svd(P - P.mean(axis=0), full_matrices=True)
        best = None
        for A in (np.eye(3), Vt.T):
            s = P @ A
            lo, hi = s.min(axis=0), s.max(axis=0)
            box = cls(A @ ((lo + hi) / 2), A, (hi - lo) / 2)
            if best is None or np.prod(box.half) < np.prod(best.half):
                best = box
        return best

    def placed(self, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(centres (..., 3), axes (..., 3, 3))`` of the box carried by the frames ``(R (..., 3, 3), p (..., 3))``."""
        return p + R @ self.centre, R @ self.axes


def boxes_overlap(c1, A1, e1, c2, A2, e2) -> np.ndarray:
    """Whether boxes ``(c1, A1, e1)`` and ``(c2, A2, e2)`` may intersect (no separating axis; see the module).

    Args:
        c1, c2: ``(..., 3)`` centres; A1, A2: ``(..., 3, 3)`` axes (columns);
            e1, e2: ``(..., 3)`` half extents. All broadcast together.

    Returns:
        ``(...)`` boolean: ``False`` proves the boxes disjoint.
    """
    A1, A2 = np.asarray(A1, dtype=float), np.asarray(A2, dtype=float)
    e1, e2 = np.asarray(e1, dtype=float), np.asarray(e2, dtype=float)
    R = np.swapaxes(A1, -1, -2) @ A2
    t = (np.swapaxes(A1, -1, -2) @ (np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float))[..., None])[..., 0]
    absR = np.abs(R) + _EPS
    sep = np.any(np.abs(t) > e1 + (absR @ e2[..., None])[..., 0], axis=-1)
    tb = (np.swapaxes(R, -1, -2) @ t[..., None])[..., 0]
    sep |= np.any(np.abs(tb) > (np.swapaxes(absR, -1, -2) @ e1[..., None])[..., 0] + e2, axis=-1)
    for i, (i1, i2) in enumerate(_CYCLE):
        for k, (k1, k2) in enumerate(_CYCLE):
            ra = e1[..., i1] * absR[..., i2, k] + e1[..., i2] * absR[..., i1, k]
            rb = e2[..., k1] * absR[..., i, k2] + e2[..., k2] * absR[..., i, k1]
            sep |= np.abs(t[..., i2] * R[..., i1, k] - t[..., i1] * R[..., i2, k]) > ra + rb
    return ~sep

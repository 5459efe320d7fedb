r"""The executed policy's final approach: a ball round the goal in which the distance to it must shrink
(docs/math.md §8, "The goal ball").

With :math:`e = x - x_g` and the action :math:`u`, the squared distance :math:`V = \lVert e \rVert^2`
changes at :math:`\dot V = 2 e^\top u`. Inside the ball :math:`\lVert e \rVert \le r` an action is kept
when it approaches the goal at the rate :math:`\kappa` at least, :math:`e^\top u \le -\kappa \lVert e
\rVert^2`, and otherwise replaced by the nearest action that does (the Euclidean projection onto that
half-space):

.. math::
    u' = u - \frac{\max(0,\; e^\top u + \kappa \lVert e \rVert^2)}{\lVert e \rVert^2}\, e .

Then :math:`\dot V \le -2\kappa V` in the ball: it is never left once entered, holds no point but the
goal where the action vanishes, and the distance falls from :math:`r` to the goal tolerance within
:math:`\ln(r / \text{tol}) / \kappa`. Outside the ball the action is unchanged.

:meth:`GoalBall.fit` takes :math:`r` and :math:`\kappa` from the demonstrations alone, in their own units:
:math:`r` is a fraction of the distance of the nearest demonstrated sample (outside the tolerance) that
moves away from the goal, so the demonstrations themselves approach monotonically in the ball, and
:math:`\kappa` a low quantile of the demonstrated approach rates :math:`-e^\top u / \lVert e \rVert^2` in
it, a rate the demonstrated motion itself keeps.
"""

from __future__ import annotations

import numpy as np

from ._validation import as_finite_array, frozen
from .errors import InvalidInputError

__all__ = ["GoalBall", "RADIUS_FRACTION", "RATE_QUANTILE"]

#: The ball's radius as a fraction of the distance at which the nearest demonstrated sample moves away
#: from the goal (on the LASA shapes the whole monotone region, fraction 1, bent the demonstrated approaches).
RADIUS_FRACTION = 1.0 / 3.0
#: The approach rate κ: this quantile of the demonstrated rates in the ball.
RATE_QUANTILE = 0.1


class GoalBall:
    """The goal ball: ``project(X, U)`` enforces ``eᵀu <= -κ ‖e‖²`` within ``‖e‖ <= r`` (module docstring).

    Args:
        goal: ``(D,)`` goal.
        radius: ``r > 0``.
        rate: ``κ > 0`` (1 / time).
    """

    def __init__(self, goal, radius: float, rate: float):
        self.goal = frozen(as_finite_array(goal, "goal", ndim=1))
        for name, value in (("radius", radius), ("rate", rate)):
            if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"goal ball {name} must be finite and > 0, got {value!r}")
        self.radius = float(radius)
        self.rate = float(rate)

    def __repr__(self) -> str:
        return f"GoalBall(radius={self.radius:.4g}, rate={self.rate:.4g})"

    @classmethod
    def fit(cls, goal, states, actions, tolerance: float, fraction: float = RADIUS_FRACTION,
            quantile: float = RATE_QUANTILE) -> "GoalBall | None":
        """The ball of the demonstrated ``states`` ``(N, D)`` and ``actions`` ``(N, D)``; ``None`` when no
        demonstrated sample lies in it beyond ``tolerance`` (nothing to take the rate from) or the rate there
        is not positive.

        Raises:
            InvalidInputError: mismatched or non-finite arrays, a tolerance that is not >= 0, a fraction
                outside ``(0, 1]`` or a quantile outside ``[0, 1]``.
        """
        g = as_finite_array(goal, "goal", ndim=1)
        S = as_finite_array(states, "states", ndim=2)
        A = as_finite_array(actions, "actions", ndim=2)
        if S.shape != A.shape or S.shape[1] != g.shape[0]:
            raise InvalidInputError(f"states and actions must both be (N, {g.shape[0]}), got {S.shape} and {A.shape}")
        if isinstance(tolerance, bool) or not (np.isfinite(tolerance) and tolerance >= 0):
            raise InvalidInputError(f"tolerance must be finite and >= 0, got {tolerance!r}")
        if not (0 < fraction <= 1) or not (0 <= quantile <= 1):
            raise InvalidInputError(f"fraction must be in (0, 1] and quantile in [0, 1], got {fraction!r}, {quantile!r}")
        e = S - g
        d = np.linalg.norm(e, axis=1)
        outside = d > tolerance
        if not np.any(outside):
            return None
        rate = -np.einsum("ij,ij->i", e[outside], A[outside]) / d[outside] ** 2
        away = rate < 0
        monotone = float(np.min(d[outside][away])) if np.any(away) else float(np.max(d))
        radius = fraction * monotone
        inside = d[outside] <= radius
        if not np.any(inside):
            return None
        kappa = float(np.quantile(rate[inside], quantile))
        return cls(g, radius, kappa) if kappa > 0 else None

    def project(self, X, U) -> np.ndarray:
        """Actions ``U`` at states ``X`` (``(N, D)`` each, or ``(D,)``) with the ball's constraint enforced."""
        X = np.asarray(X, dtype=float)
        U = np.array(U, dtype=float)
        e = X - self.goal
        d2 = np.sum(e * e, axis=-1)
        slack = np.sum(e * U, axis=-1) + self.rate * d2
        active = (d2 <= self.radius ** 2) & (slack > 0) & (d2 > 0)
        scale = np.where(active, slack / np.where(d2 > 0, d2, 1.0), 0.0)
        return U - scale[..., None] * e

    def to_dict(self) -> dict:
        return {"goal": self.goal.tolist(), "radius": self.radius, "rate": self.rate}

    @classmethod
    def from_dict(cls, data: dict) -> "GoalBall":
        return cls(data["goal"], data["radius"], data["rate"])

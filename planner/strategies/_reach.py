"""The rollout strategies' ``reach`` in a state space of any dimension (docs/math.md §12)."""

from __future__ import annotations

import math

__all__ = ["REFERENCE_DIM", "reach_in"]

#: The dimension a strategy's ``reach`` option is stated for: a 2-D state (the 2D kind's position).
REFERENCE_DIM = 2


def _ball_volume(dim: int) -> float:
    """Volume of the unit ball in ``dim`` dimensions, ``π^{d/2} / Γ(d/2 + 1)``."""
    return math.pi ** (dim / 2) / math.gamma(dim / 2 + 1)


def reach_in(reach: float, dim: int) -> float:
    r"""The radius in ``dim`` dimensions that covers the fraction of the scaled region that ``reach`` covers in 2-D.

    In units of the region's extent the region is the unit cube, and a ball of radius :math:`r`
    covers the fraction :math:`V_d r^d` of it (:math:`V_d` the unit ball's volume). Equal fractions,

    .. math::
        V_d\, r_d^{\,d} = V_2\, r^2 \quad\Longrightarrow\quad r_d = \big(V_2 r^2 / V_d\big)^{1/d},

    keep a neighbourhood as selective in a 4-D cup pose as in a 2-D position: with the 2-D reach
    unchanged, a 4-D ball of radius 0.05 holds a 100th of the 2-D fraction, and among a few dozen
    candidates nothing but a path's own start falls in it. ``reach_in(r, 2) == r`` exactly.
    """
    dim = int(dim)
    if dim < 1:
        raise ValueError(f"a state space has at least one dimension, got {dim}")
    if dim == REFERENCE_DIM or reach == 0.0:
        return float(reach)
    return float((_ball_volume(REFERENCE_DIM) * reach ** REFERENCE_DIM / _ball_volume(dim)) ** (1.0 / dim))

"""Clearance from axis-aligned rectangles (boxes) through a smooth signed distance."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Constraint, ConstraintRows

__all__ = ["BoxClearance", "smooth_box_distance"]


def _softplus(z, tau):
    # τ log(1 + e^{z/τ}), written to stay finite for large |z|.
    return ca.fmax(z, 0) + tau * ca.log1p(ca.exp(-ca.fabs(z) / tau))


def smooth_box_distance(x, center, half_size, tau: float):
    """A smooth approximation of the signed distance from ``x`` to a box.

    With ``|z|_τ = sqrt(z² + τ²)``, ``softplus_τ`` and the log-sum-exp max::

        q_i = |x_i - c_i|_τ - h_i
        d   = sqrt(Σ_i softplus_τ(q_i)² + τ²) - softplus_τ(-smax_τ(q))

    It is C∞ and satisfies ``d_exact - τ ln 2 <= d <= d_exact + bias(τ, n)``
    with :meth:`BoxClearance.bias` (the upper bound is what feasibility needs).
    """
    n = len(center)
    q = [ca.sqrt((x[i] - center[i]) ** 2 + tau**2) - half_size[i] for i in range(n)]
    qv = ca.vertcat(*q)
    # + τ² keeps the root differentiable where every softplus underflows to 0.
    outside = ca.sqrt(ca.sumsqr(ca.vertcat(*[_softplus(qi, tau) for qi in q])) + tau**2)
    smax = tau * ca.logsumexp(qv / tau)
    return outside - _softplus(-smax, tau)


class BoxClearance(Constraint):
    """``d(x, box_k) >= margin`` for every axis-aligned box ``k`` (one NLP row each).

    ``d`` is :func:`smooth_box_distance`, which over-estimates the exact signed
    distance by at most :meth:`bias`; the rows therefore require
    ``d >= margin + bias`` so that every accepted point keeps the exact margin.

    Args:
        centers: ``(M, D)`` box centres; half_sizes: ``(M, D)`` positive.
        margin: the clearance to keep (the exact distance).
        tau: smoothing length (small compared with the boxes).
    """

    name = "box_clearance"

    def __init__(self, centers, half_sizes, margin: float = 0.0, tau: float = 1e-4):
        c = np.atleast_2d(np.asarray(centers, dtype=float))
        h = np.atleast_2d(np.asarray(half_sizes, dtype=float))
        if c.shape != h.shape:
            raise InvalidInputError(f"centers {c.shape} and half_sizes {h.shape} must have the same shape")
        if np.any(h <= 0) or not np.all(np.isfinite(c)) or not np.all(np.isfinite(h)):
            raise InvalidInputError("box half sizes must be positive and finite")
        if margin < 0 or tau <= 0:
            raise InvalidInputError(f"margin must be >= 0 and tau > 0, got {margin}, {tau}")
        self.centers, self.half_sizes = c, h
        self.margin, self.tau = float(margin), float(tau)

    @staticmethod
    def bias(tau: float, dim: int) -> float:
        """Upper bound of ``d - d_exact``: ``τ(1 + ln 2)·√n + τ + τ(1 + ln n)``."""
        return tau * (1 + np.log(2)) * np.sqrt(dim) + tau + tau * (1 + np.log(dim))

    def rows(self, x):
        dim = self.centers.shape[1]
        g = ca.vertcat(*[smooth_box_distance(x, c, h, self.tau) for c, h in zip(self.centers, self.half_sizes)])
        lb = np.full(len(self.centers), self.margin + self.bias(self.tau, dim))
        return ConstraintRows(g, lb, np.full(len(self.centers), np.inf))

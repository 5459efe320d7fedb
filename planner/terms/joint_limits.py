"""Soft joint limits: a sum of log normal-CDF barriers per joint and side."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["JointLimits", "log_ndtr"]

_SQRT2 = float(np.sqrt(2.0))


_NR_ERFC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806,
            0.27886807, -1.13520398, 1.48851587, -0.82215223, 0.17087277)


def _log_erfc_nonneg(x):
    """``log erfc(x)`` for ``x >= 0`` without underflow (Chebyshev fit, Numerical Recipes ``erfcc``).

    ``erfc(x) ≈ t exp(-x² + P(t))``, ``t = 1/(1 + x/2)``, fractional error below 1.2e-7
    everywhere, so ``log erfc = log t - x² + P(t)`` is accurate to ~1.2e-7 absolute
    for every ``x >= 0`` (CasADi 3.8 has ``erf`` but no ``erfc``).
    """
    t = 1.0 / (1.0 + 0.5 * x)
    poly = _NR_ERFC[-1]
    for c in reversed(_NR_ERFC[:-1]):
        poly = c + t * poly
    return ca.log(t) - x * x + poly


def log_ndtr(z):
    """``log Φ(z)`` for a CasADi expression, stable for very negative ``z``.

    ``Φ(z) = ½ erfc(-z/√2)``: for ``z <= 0``, ``log Φ = log ½ + log erfc(|z|/√2)``
    from :func:`_log_erfc_nonneg` (no underflow however negative ``z`` is); for
    ``z > 0``, ``log Φ = log1p(-½ erfc(z/√2))``. Absolute error below ~2e-7 (the
    numpy twin is ``scipy.special.log_ndtr``; a test pins them).
    """
    a = ca.fabs(z) / _SQRT2
    lec = _log_erfc_nonneg(a)
    neg = np.log(0.5) + lec
    pos = ca.log1p(-0.5 * ca.exp(lec))
    return ca.if_else(z <= 0, neg, pos)


class JointLimits(Term):
    """``w Σ_j [log Φ((q_j - q_min,j)/σ) + log Φ((q_max,j - q_j)/σ)]`` (math.md §6).

    Near zero well inside the limits, ``≈ -z²/2`` (a steep quadratic wall)
    beyond them.

    Args:
        lower, upper: ``(n,)`` joint limits; sigma: barrier width (rad); weight: ``w``.
    """

    name = "joint_limits"

    def __init__(self, lower, upper, sigma: float = 0.05, weight: float = 1.0):
        lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if lo.ndim != 1 or lo.shape != hi.shape or np.any(hi <= lo) or not np.all(np.isfinite(lo) & np.isfinite(hi)):
            raise InvalidInputError("joint limits need finite lower < upper of the same length")
        if not sigma > 0:
            raise InvalidInputError(f"sigma must be positive, got {sigma}")
        self.lower, self.upper, self.sigma, self.weight = lo, hi, float(sigma), float(weight)

    @property
    def input_dim(self) -> int:
        return int(np.size(self.lower))

    def expression(self, x, p):
        lo, hi = ca.DM(self.lower), ca.DM(self.upper)
        z_lo = (x - lo) / self.sigma
        z_hi = (hi - x) / self.sigma
        return self.weight * (ca.sum1(log_ndtr(z_lo)) + ca.sum1(log_ndtr(z_hi)))

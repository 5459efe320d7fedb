"""``β log p_sim(x)``: a Gaussian standing in for the uniform region of interest."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["RegionPrior"]


class RegionPrior(Term):
    """``β log N(x | (a+b)/2, diag((b-a)²/12))`` for the box ``[a, b]`` (math.md §6).

    The Gaussian has the mean and variance of the uniform distribution on the
    box, so it is finite and differentiable everywhere (the uniform's log is
    ``-∞`` outside and has no gradient at the border).
    """

    name = "region_prior"

    def __init__(self, low, high, beta: float = 1.0):
        low = np.asarray(low, dtype=float)
        high = np.asarray(high, dtype=float)
        if low.shape != high.shape or low.ndim != 1:
            raise InvalidInputError(f"low and high must be 1-D of the same length, got {low.shape} and {high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise InvalidInputError("the region needs finite bounds with high > low in every coordinate")
        if not np.isfinite(beta) or beta < 0:
            raise InvalidInputError(f"beta must be a non-negative number, got {beta}")
        self.mean = 0.5 * (low + high)
        self.var = (high - low) ** 2 / 12.0
        self.beta = float(beta)

    def expression(self, x, p):
        d = x - ca.DM(self.mean)
        logn = -0.5 * ca.sum1(d * d / ca.DM(self.var)) - 0.5 * float(np.sum(np.log(2 * np.pi * self.var)))
        return self.beta * logn

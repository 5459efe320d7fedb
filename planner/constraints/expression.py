"""A user-defined constraint given as a CasADi expression builder."""

from __future__ import annotations

from typing import Callable

import numpy as np

from .base import Constraint, ConstraintRows

__all__ = ["ExpressionConstraint"]


class ExpressionConstraint(Constraint):
    """``lb <= build(x) <= ub`` for any CasADi-expressible ``build``."""

    def __init__(self, build: Callable, lb, ub, name: str = "expression"):
        self.build, self.name = build, name
        self.lb = np.atleast_1d(np.asarray(lb, dtype=float))
        self.ub = np.atleast_1d(np.asarray(ub, dtype=float))

    def rows(self, x):
        g = self.build(x)
        n = g.shape[0]
        return ConstraintRows(g, np.broadcast_to(self.lb, (n,)).copy(), np.broadcast_to(self.ub, (n,)).copy())

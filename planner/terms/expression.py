"""A user-defined term: any CasADi expression builder."""

from __future__ import annotations

from typing import Callable

import casadi as ca

from .base import Term

__all__ = ["ExpressionTerm"]


class ExpressionTerm(Term):
    """Wraps ``build(x) -> scalar CasADi expression`` (no parameters) as a term.

    Example: ``ExpressionTerm(lambda x: -10 * ca.sumsqr(x - goal), name="near_goal")``.
    """

    def __init__(self, build: Callable[[ca.SX], ca.SX], name: str = "expression", weight: float = 1.0):
        self.build = build
        self.name = name
        self.weight = float(weight)

    def expression(self, x, p):
        return self.weight * self.build(x)

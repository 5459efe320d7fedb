"""The interface every feasibility constraint of the query NLP implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import casadi as ca
import numpy as np

__all__ = ["Constraint", "ConstraintRows"]


class ConstraintRows(NamedTuple):
    """``lb <= g(x) <= ub`` rows contributed by one constraint."""

    g: ca.MX
    lb: np.ndarray
    ub: np.ndarray


class Constraint(ABC):
    """Hard feasibility of a query point: rows ``lb <= g(x) <= ub`` of the NLP.

    Attributes:
        name: short name used in reports.
        exact_hessian: False when ``g`` contains a ``casadi.Callback`` (no
            second derivatives); the solver then switches IPOPT to the
            limited-memory Hessian approximation.
    """

    name: str = "constraint"
    exact_hessian: bool = True

    @abstractmethod
    def rows(self, x: ca.MX) -> ConstraintRows:
        """The constraint rows as CasADi expressions of ``x``."""

"""Typed exceptions of the numerical layers (the robot layer's own are in ``robot/errors.py``).

All errors of the project derive from :class:`ActiveBGMMError`. Input problems also derive
from :class:`ValueError` so callers that already catch ``ValueError`` keep
working.
"""

from __future__ import annotations

__all__ = [
    "ActiveBGMMError",
    "InvalidInputError",
    "NotFittedError",
    "InfeasibleError",
    "SolverError",
    "MissingDependencyError",
]


class ActiveBGMMError(Exception):
    """Root of every error raised by this project."""


class InvalidInputError(ActiveBGMMError, ValueError):
    """An argument has the wrong shape, a non-finite value or is out of range."""


class NotFittedError(ActiveBGMMError, ValueError):
    """A model was used before ``fit`` was called."""


class InfeasibleError(ActiveBGMMError, ValueError):
    """A configuration or region violates the task's feasibility constraints."""


class SolverError(ActiveBGMMError, RuntimeError):
    """A numerical solver (IPOPT, the teacher's planner) failed."""


class MissingDependencyError(ActiveBGMMError, ImportError):
    """An optional dependency is not installed (the message names the extra that brings it)."""

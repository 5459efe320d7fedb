"""A Gaussian-like prior keeping the tool (cup) axis vertical, yaw free."""

from __future__ import annotations

from typing import Callable

import casadi as ca

from models.errors import InvalidInputError

from .base import Term

__all__ = ["UprightPrior"]


class UprightPrior(Term):
    """``-w (1 - cos θ(x)) / σ²`` with ``θ`` the tilt of the tool axis from vertical.

    ``1 - cos θ = 2 sin²(θ/2) = θ²/2 + O(θ⁴)``, so this is the Gaussian
    ``log N(θ | 0, σ²)`` (up to a constant) to second order, while being smooth
    everywhere (``θ`` itself is not differentiable at 0) and monotone on
    ``[0, π]`` (upside down is the worst). Rotation about the vertical is free.

    Args:
        versine: CasADi expression builder ``x -> 1 - cos θ(x)`` (for the Panda,
            ``robot.panda.kinematics.tilt_versine`` of the symbolic cup rotation).
        sigma: tilt scale (rad); weight: ``w``.
    """

    name = "upright"

    def __init__(self, versine: Callable[[ca.SX], ca.SX], sigma: float = 0.1, weight: float = 1.0):
        if not sigma > 0:
            raise InvalidInputError(f"sigma must be positive, got {sigma}")
        self.versine, self.sigma, self.weight = versine, float(sigma), float(weight)

    def expression(self, x, p):
        return -self.weight * self.versine(x) / self.sigma**2

"""A Gaussian prior keeping a tool axis vertical (yaw free)."""

from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["UprightPrior"]


class UprightPrior(Term):
    """``-w |a(q) - e_z|² / (2σ²)``, ``a(q) = R(q) e_axis`` the tool axis in the world.

    ``|a - e_z|² = 2(1 - cos θ) = 4 sin²(θ/2)`` with ``θ`` the tilt of the axis
    from vertical: a Gaussian on the axis direction centred on upright, which
    equals the Gaussian ``-θ²/(2σ²)`` to second order, is monotone in ``θ`` on
    ``[0, π]`` (upside-down is the worst) and smooth everywhere (``θ`` itself is
    not differentiable at 0). Rotation about the vertical (yaw) is free.

    Args:
        rotation: CasADi function ``q -> R (3×3)`` (world orientation of the tool frame).
        sigma: tilt scale (rad); weight: ``w``; axis: the tool axis in the tool frame.
    """

    name = "upright"

    def __init__(self, rotation: Callable, sigma: float = 0.1, weight: float = 1.0, axis=(0.0, 0.0, 1.0)):
        if not sigma > 0:
            raise InvalidInputError(f"sigma must be positive, got {sigma}")
        axis = np.asarray(axis, dtype=float)
        if axis.shape != (3,) or not np.isclose(np.linalg.norm(axis), 1.0):
            raise InvalidInputError("axis must be a unit 3-vector")
        self.rotation, self.sigma, self.weight, self.axis = rotation, float(sigma), float(weight), axis

    def expression(self, x, p):
        R = self.rotation(x)
        a = ca.mtimes(R, ca.DM(self.axis))
        return -self.weight * ca.sumsqr(a - ca.DM([0.0, 0.0, 1.0])) / (2 * self.sigma**2)

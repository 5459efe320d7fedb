"""``β log p_sim(x)``: Gaussians standing in for the uniform region of interest (one box, or a union)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["RegionPrior"]


class RegionPrior(Term):
    r"""``β log p_sim(x)`` for a region of interest made of boxes ``[a_b, b_b]`` (math.md §6).

    Each box is replaced by the Gaussian with the mean and variance of the
    uniform distribution on it, and the boxes are mixed by volume:

    .. math::
        p_\mathrm{sim}(x) = \sum_b w_b\, \mathcal N\big(x \mid \tfrac{a_b+b_b}{2},
            \operatorname{diag}\tfrac{(b_b-a_b)^2}{12}\big), \qquad
        w_b \propto \prod_d (b_{b,d} - a_{b,d}),

    so it is finite and differentiable everywhere (the uniform's log is
    ``-∞`` outside and has no gradient at the border). With one box this is
    ``β log N(x | (a+b)/2, diag((b-a)²/12))``.

    Args:
        low, high: ``(D,)`` for one box, or ``(B, D)`` for a union of ``B`` boxes.
        beta: the weight ``β ≥ 0``.
    """

    name = "region_prior"

    def __init__(self, low, high, beta: float = 1.0):
        low = np.asarray(low, dtype=float)
        high = np.asarray(high, dtype=float)
        if low.shape != high.shape or low.ndim not in (1, 2) or low.size == 0:
            raise InvalidInputError(
                f"low and high must both be (D,) or (B, D) of the same shape, got {low.shape} and {high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise InvalidInputError("the region needs finite bounds with high > low in every coordinate")
        if not np.isfinite(beta) or beta < 0:
            raise InvalidInputError(f"beta must be a non-negative number, got {beta}")
        low, high = np.atleast_2d(low), np.atleast_2d(high)
        self.means = 0.5 * (low + high)
        self.vars = (high - low) ** 2 / 12.0
        log_volume = np.sum(np.log(high - low), axis=1)
        self.log_weights = log_volume - np.logaddexp.reduce(log_volume)
        self.beta = float(beta)

    @property
    def input_dim(self) -> int:
        return int(self.means.shape[1])

    @property
    def mean(self) -> np.ndarray:
        """The first box's mean (the only one for a single box)."""
        return self.means[0]

    @property
    def var(self) -> np.ndarray:
        """The first box's variances (the only ones for a single box)."""
        return self.vars[0]

    def log_density(self, X) -> np.ndarray:
        """``log p_sim`` at the rows of ``X (N, D)`` (numpy; the same formula)."""
        return np.logaddexp.reduce(self._box_terms(np.atleast_2d(np.asarray(X, dtype=float)).T), axis=0)

    def _box_terms(self, X: np.ndarray) -> np.ndarray:
        """``log w_b + log N_b(x)`` for every box and column of ``X (D, N)``: ``(B, N)``."""
        d = X[None] - self.means[:, :, None]  # (B, D, N)
        return (-0.5 * np.sum(d * d / self.vars[:, :, None], axis=1)
                - 0.5 * np.sum(np.log(2 * np.pi * self.vars), axis=1)[:, None] + self.log_weights[:, None])

    def expression(self, x, p):
        parts = []
        for m, v, lw in zip(self.means, self.vars, self.log_weights):
            d = x - ca.DM(m)
            parts.append(-0.5 * ca.sum1(d * d / ca.DM(v)) - 0.5 * float(np.sum(np.log(2 * np.pi * v))) + float(lw))
        if len(parts) == 1:
            return self.beta * parts[0]
        stacked = ca.vertcat(*parts)
        top = ca.mmax(stacked)
        return self.beta * (top + ca.log(ca.sum1(ca.exp(stacked - top))))

    def value_and_gradient(self, X, p):
        """``β log p_sim`` and its gradient at the columns of ``X (D, N)`` (numpy; the formula above)."""
        value, grad, _ = self._derivatives(X, hessian=False)
        return value, grad

    def value_gradient_hessian(self, X, p):
        """``β log p_sim``, its gradient and Hessian at the columns of ``X (D, N)``. With the box
        responsibilities ``r_b = softmax_b(log w_b + log N_b(x))`` and ``a_b = -(x - m_b)/v_b``::

            ∇ = β Σ_b r_b a_b,   ∇² = β (Σ_b r_b (a_b a_bᵀ - diag(1/v_b)) - ḡ ḡᵀ),   ḡ = Σ_b r_b a_b
        """
        return self._derivatives(X, hessian=True)

    def _derivatives(self, X, hessian: bool):
        X = np.asarray(X, dtype=float)
        a = -(X[None] - self.means[:, :, None]) / self.vars[:, :, None]  # (B, D, N)
        logn = self._box_terms(X)
        top = np.max(logn, axis=0)
        e = np.exp(logn - top)
        total = np.sum(e, axis=0)
        r = e / total  # (B, N)
        value = self.beta * (top + np.log(total))
        g_bar = np.einsum("bn,bdn->dn", r, a)
        hess = None
        if hessian:
            hess = self.beta * (np.einsum("bn,bdn,ben->den", r, a, a)
                                - np.einsum("bn,bd->dn", r, 1.0 / self.vars)[:, None, :] * np.eye(X.shape[0])[:, :, None]
                                - g_bar[:, None, :] * g_bar[None, :, :])
        return value, self.beta * g_bar, hess

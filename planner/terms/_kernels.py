r"""The log-sum-exp of Gaussian kernels that the rollout-aware terms are made of (CasADi and numpy).

.. math::
    L(x) = \log\Big( e^{c} + \sum_{i=1}^{M} \exp\big(b_i - \tfrac12 \lVert (x - y_i) \odot \sigma \rVert^2\big) \Big)

with centres :math:`y_i`, log weights :math:`b_i` (a padded centre has :data:`PADDED_LOG_WEIGHT`, an exact
zero weight), per-coordinate inverse widths :math:`\sigma` and an optional floor :math:`e^{c}` (none: the
sum alone). With :math:`a_i = b_i - \tfrac12\lVert (x - y_i)\odot\sigma\rVert^2`, the softmax
:math:`\pi_i = e^{a_i} / e^{L}` and :math:`g_i = -\sigma^2 \odot (x - y_i)`,

.. math::
    \nabla L = \sum_i \pi_i g_i = \bar g, \qquad
    \nabla^2 L = \sum_i \pi_i g_i g_i^\top - \operatorname{diag}(\sigma^2) \sum_i \pi_i - \bar g \bar g^\top

(the floor's entry has no gradient). Both forms subtract the largest exponent before ``exp``, so
nothing overflows and the far kernels underflow only where they are negligible.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["PADDED_LOG_WEIGHT", "KernelTerm", "check_scale", "kernel_lse_casadi", "kernel_lse_numpy", "unpack"]

#: Log weight of an unused centre: ``exp(-1e3)`` is an exact zero in double precision, every value stays finite.
PADDED_LOG_WEIGHT = -1.0e3


def unpack(p, dim: int, size: int):
    """``(σ (D,), Y (M, D), b (M,))`` from the parameter vector ``[σ, vec(Y) row-major, b]`` (numpy or CasADi)."""
    sigma = p[:dim]
    if isinstance(p, np.ndarray):
        return sigma, p[dim : dim + size * dim].reshape(size, dim), p[dim + size * dim : dim + size * dim + size]
    Y = ca.reshape(p[dim : dim + size * dim], dim, size).T
    return sigma, Y, p[dim + size * dim : dim + size * dim + size]


def kernel_lse_casadi(X, p, dim: int, size: int, floor: float | None):
    """``L`` at every column of ``X (D, N)`` (SX or MX): a ``(1, N)`` row (module docstring)."""
    sigma, Y, b = unpack(p, dim, size)
    s2 = sigma * sigma  # (D, 1)
    # ‖(x - y)⊙σ‖² = (Y²) σ² - 2 (Y ⊙ σ²ᵀ) x + σ²ᵀ x², for all centres and columns at once
    n = X.shape[1]
    quad = (ca.repmat(ca.mtimes(Y * Y, s2), 1, n) - 2 * ca.mtimes(Y * ca.repmat(s2.T, size, 1), X)
            + ca.repmat(ca.mtimes(s2.T, X * X), size, 1))
    A = ca.repmat(b, 1, n) - 0.5 * quad  # (M, N)
    if floor is not None:
        A = ca.vertcat(ca.DM.ones(1, n) * float(floor), A)
    cols = []
    for j in range(n):
        a = A[:, j]
        top = ca.mmax(a)  # its derivative cancels: d/dt [t + log Σ exp(a - t)] = 0
        cols.append(top + ca.log(ca.sum1(ca.exp(a - top))))
    return ca.horzcat(*cols)


def kernel_lse_numpy(X: np.ndarray, p: np.ndarray, dim: int, size: int, floor: float | None, hessian: bool = False):
    """``(L (N,), ∇L (D, N), ∇²L (D, D, N) or None)`` at the columns of ``X (D, N)`` (module docstring)."""
    X = np.asarray(X, dtype=float)
    sigma, Y, b = unpack(np.asarray(p, dtype=float).reshape(-1), dim, size)
    used = b > 0.5 * PADDED_LOG_WEIGHT  # a padded centre adds an exact zero: left out
    if not used.all() and (used.any() or floor is not None):
        Y, b = Y[used], b[used]
    s2 = sigma * sigma
    diff = X[None, :, :] - Y[:, :, None]  # (M, D, N)
    A = b[:, None] - 0.5 * np.einsum("mdn,d->mn", diff * diff, s2)
    top = A.max(axis=0) if len(A) else np.full(X.shape[1], -np.inf)
    if floor is not None:
        top = np.maximum(top, floor)
    e = np.exp(A - top)
    total = e.sum(axis=0) + (np.exp(floor - top) if floor is not None else 0.0)
    pi = e / total  # (M, N)
    value = top + np.log(total)
    G = -s2[None, :, None] * diff  # (M, D, N)
    grad = np.einsum("mn,mdn->dn", pi, G)
    hess = None
    if hessian:
        hess = (np.einsum("mn,mdn,men->den", pi, G, G)
                - np.eye(dim)[:, :, None] * (s2[:, None] * pi.sum(axis=0)[None, :])[:, None, :]
                - grad[:, None, :] * grad[None, :, :])
    return value, grad, hess


def check_scale(scale, dim: int) -> np.ndarray:
    """``scale`` as a ``(dim,)`` array of finite positive extents.

    Raises:
        InvalidInputError: another shape, or an extent that is not finite and > 0.
    """
    scale = np.asarray(scale, dtype=float).reshape(-1)
    if scale.shape != (dim,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise InvalidInputError(f"scale must be ({dim},) finite and > 0, got {scale}")
    return scale


class KernelTerm(Term):
    """A term made of kernel log-sum-exps with a fixed number of centres: what the rollout-aware terms share.

    A subclass sets its numeric parameters in ``self._p``, implements :meth:`batch_expression` (also its
    one-point :meth:`expression`) and ``_derivatives(X, p, hessian) -> (value, gradient, Hessian or None)``,
    the numpy closed form behind :meth:`value_and_gradient` and :meth:`value_gradient_hessian`.

    Args:
        dim: the dimension of the points; size: the number of centres; positive: named numbers that must be
            finite and > 0.
    """

    def __init__(self, dim: int, size: int, **positive: float):
        for name, value in (("dim", dim), ("size", size)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InvalidInputError(f"{name} must be an integer >= 1, got {value!r}")
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be finite and > 0, got {value}")
        self.dim, self.size = int(dim), int(size)
        self._p = np.zeros(0)
        self._used = 0

    @property
    def input_dim(self) -> int:
        return self.dim

    @property
    def n_params(self) -> int:
        """A scale ``(D,)`` and, per centre, its point ``(D,)`` and weight (a subclass with more per centre
        overrides it)."""
        return self.dim + self.size * (self.dim + 1)

    @property
    def n_used(self) -> int:
        """Centres in use (the rest have zero weight)."""
        return self._used

    def parameters(self) -> np.ndarray:
        return self._p.copy()

    def expression(self, x, p):
        return self.batch_expression(x, p)

    def value_and_gradient(self, X, p):
        """The term and its gradient at the columns of ``X (D, N)`` (numpy, the class docstring's formula)."""
        value, grad, _ = self._derivatives(X, p, hessian=False)
        return value, grad

    def value_gradient_hessian(self, X, p):
        """The term, its gradient and Hessian at the columns of ``X (D, N)`` (numpy)."""
        return self._derivatives(X, p, hessian=True)

    def _derivatives(self, X, p, hessian: bool):
        raise NotImplementedError

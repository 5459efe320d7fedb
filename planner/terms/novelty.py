r"""``½ log(softmin_m ‖(x - d_m) ⊘ s‖² + τ)``: the log of a smooth distance to the nearest demonstrated state."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from ._kernels import PADDED_LOG_WEIGHT, KernelTerm, check_scale, kernel_lse_casadi, kernel_lse_numpy

__all__ = ["Novelty", "grid_thin"]


def grid_thin(X: np.ndarray, cell: float, max_points: int) -> np.ndarray:
    """The first row of ``X (N, D)`` in each cube of side ``cell`` (doubled until at most ``max_points`` remain)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    while True:
        _, first = np.unique(np.floor(X / cell), axis=0, return_index=True)
        if len(first) <= max_points:
            return X[np.sort(first)]
        cell *= 2.0


class Novelty(KernelTerm):
    r"""The log of a smooth distance from :math:`x` to the nearest demonstrated state :math:`d_m`.

    .. math::
        S(x) = -\tau \log \frac{1}{n} \sum_{m=1}^{n} \exp\Big(-\frac{\lVert (x - d_m)\oslash s\rVert^2}{\tau}\Big),
        \qquad \nu(x) = \tfrac12 \log\big(S(x) + \tau\big),

    a soft minimum of the squared scaled distances, with
    :math:`\min_m \lVert (x - d_m)\oslash s\rVert^2 \le S(x) \le \min_m \lVert (x - d_m)\oslash s\rVert^2
    + \tau \log n`, so :math:`\nu` is the log distance of :class:`~planner.strategies.VisitsStrategy`'s
    novelty factor, smooth, floored at :math:`\tfrac12\log\tau` on the demonstrations; :math:`\tau = h^2` with
    :math:`h` the ``width`` in units of the extent. With :math:`L = \log\sum_m \exp(b_m - \tfrac12
    \lVert (x-d_m)\odot\sigma\rVert^2)`, :math:`b_m = -\log n`, :math:`\sigma = \sqrt{2/\tau} \oslash s`
    (``planner/terms/_kernels.py``): :math:`S = -\tau L`,

    .. math::
        \nabla\nu = -\frac{\tau \nabla L}{2(S + \tau)}, \qquad
        \nabla^2\nu = -\frac{\tau \nabla^2 L}{2(S + \tau)} - \frac{\tau^2 \nabla L \nabla L^\top}{2(S + \tau)^2}.

    The parameters have a fixed size, ``[σ (D), vec(d) (M·D), b (M)]`` for ``max_states`` states (unused ones
    have an exact zero weight); :meth:`set_states` keeps one demonstrated state per cube of side :math:`h`
    (:func:`grid_thin`) so that the count stays bounded as the demonstrations grow (docs/math.md §14).

    Args:
        dim: the dimension of the points.
        width: :math:`h`, in units of the extent.
        max_states: :math:`M`.
    """

    name = "novelty"

    def __init__(self, dim: int, width: float = 0.025, max_states: int = 2000):
        super().__init__(dim, max_states, width=width)
        self.width = float(width)
        self.tau = self.width**2
        self.set_states(np.zeros((1, self.dim)), np.ones(self.dim))

    def set_states(self, states, scale) -> Novelty:
        """The demonstrated ``states (n, D)`` (``n >= 1``, in the term's units) with extent ``scale (D,)``."""
        scale = check_scale(scale, self.dim)
        states = np.atleast_2d(np.asarray(states, dtype=float))
        if states.shape[1] != self.dim or len(states) < 1:
            raise InvalidInputError(f"states must be (n >= 1, {self.dim}), got {states.shape}")
        kept = grid_thin(states / scale, self.width, self.size) * scale
        self._used = len(kept)
        centres = np.zeros((self.size, self.dim))
        centres[: len(kept)] = kept
        logw = np.full(self.size, PADDED_LOG_WEIGHT)
        logw[: len(kept)] = -np.log(len(kept))
        self._p = np.concatenate([np.sqrt(2.0 / self.tau) / scale, centres.ravel(), logw])
        return self

    def batch_expression(self, X, p):
        return 0.5 * ca.log(self.tau * (1.0 - kernel_lse_casadi(X, p, self.dim, self.size, None)))

    def _derivatives(self, X, p, hessian: bool):
        L, gL, hL = kernel_lse_numpy(X, p, self.dim, self.size, None, hessian=hessian)
        t = self.tau
        den = -t * L + t  # S + τ
        value = 0.5 * np.log(den)
        grad = -0.5 * t * gL / den
        hess = None
        if hessian:
            hess = -0.5 * t * hL / den - 0.5 * t * t * gL[:, None, :] * gL[None, :, :] / den**2
        return value, grad, hess

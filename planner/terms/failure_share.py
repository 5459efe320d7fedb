r"""``log((ε + Σ_{j∈F} k_j(x)) / (ε + Σ_j k_j(x)))``: the smoothed share of nearby candidates predicted to fail."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from ._kernels import PADDED_LOG_WEIGHT, KernelTerm, check_scale, kernel_lse_casadi, kernel_lse_numpy

__all__ = ["FailureShare"]


class FailureShare(KernelTerm):
    r"""The log of the kernel-smoothed share of the rolled-out candidates near :math:`x` that are predicted to fail.

    .. math::
        \phi(x) = \log\Big(\varepsilon + \sum_{j \in F} k_j(x)\Big) - \log\Big(\varepsilon + \sum_{j} k_j(x)\Big),
        \qquad k_j(x) = \exp\Big(-\frac{\lVert (x - c_j)\oslash s\rVert^2}{2 h^2}\Big),

    over the candidates :math:`c_j` (:math:`F`: those predicted to fail) in units of the extent :math:`s`
    (a Nadaraya–Watson estimate of the failure indicator, in log). :math:`\phi \le 0`: about 0 among
    failures and where no candidate is near, about :math:`\log(\varepsilon / \sum_j k_j)` among predicted
    successes, so an optimum stays where the executed policy is predicted to fail (``visits`` scores only
    predicted failures). Each part is the kernel log-sum-exp of ``planner/terms/_kernels.py`` on the same
    centres with two sets of log weights (:math:`0` or :data:`~planner.terms._kernels.PADDED_LOG_WEIGHT`);
    the parameters ``[1/(s h) (D), vec(c) (M·D), b_F (M), b_all (M)]`` have a fixed size (docs/math.md §14).

    Args:
        dim: the dimension of the points (the query's).
        width: :math:`h`, in units of the extent.
        max_candidates: :math:`M`.
        floor: :math:`\varepsilon`.
    """

    name = "failure_share"

    def __init__(self, dim: int, width: float = 0.05, max_candidates: int = 500, floor: float = 0.01):
        super().__init__(dim, max_candidates, width=width, floor=floor)
        self.width, self.floor = float(width), float(floor)
        self.set_candidates(np.zeros((0, self.dim)), np.zeros(0, dtype=bool), np.ones(self.dim))

    @property
    def n_params(self) -> int:
        return self.dim + self.size * (self.dim + 2)

    def set_candidates(self, candidates, fail, scale) -> FailureShare:
        """The candidates ``(n, D)`` (``n <= max_candidates``), their predicted failures ``(n,)`` and the extent ``(D,)``."""
        C = np.asarray(candidates, dtype=float).reshape(-1, self.dim)
        fail = np.asarray(fail, dtype=bool).reshape(-1)
        if len(C) > self.size or fail.shape != (len(C),):
            raise InvalidInputError(f"needs at most {self.size} candidates with one failure flag each, got {C.shape} "
                                    f"and {fail.shape}")
        scale = check_scale(scale, self.dim)
        centres = np.zeros((self.size, self.dim))
        centres[: len(C)] = C
        b_all = np.full(self.size, PADDED_LOG_WEIGHT)
        b_all[: len(C)] = 0.0
        b_fail = b_all.copy()
        b_fail[: len(C)][~fail] = PADDED_LOG_WEIGHT
        self._p = np.concatenate([1.0 / (scale * self.width), centres.ravel(), b_fail, b_all])
        return self

    def _parts(self, p, join):
        """The parameter vectors ``[σ, c, b_F]`` and ``[σ, c, b_all]`` of the two log-sum-exps."""
        head = self.dim + self.size * self.dim
        return join(p[:head], p[head : head + self.size]), join(p[:head], p[head + self.size :])

    def batch_expression(self, X, p):
        pf, pa = self._parts(p, ca.vertcat)
        c = np.log(self.floor)
        return kernel_lse_casadi(X, pf, self.dim, self.size, c) - kernel_lse_casadi(X, pa, self.dim, self.size, c)

    def _derivatives(self, X, p, hessian: bool):
        pf, pa = self._parts(np.asarray(p, dtype=float).reshape(-1), lambda a, b: np.concatenate([a, b]))
        c = np.log(self.floor)
        f = kernel_lse_numpy(X, pf, self.dim, self.size, c, hessian=hessian)
        a = kernel_lse_numpy(X, pa, self.dim, self.size, c, hessian=hessian)
        return f[0] - a[0], f[1] - a[1], None if not hessian else f[2] - a[2]

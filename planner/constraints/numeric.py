"""A user-defined constraint given as a numeric function and its Jacobian (a CasADi Callback)."""

from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Constraint, ConstraintRows

__all__ = ["NumericConstraint", "NumericCallback"]


class _Evaluator:
    """Evaluates ``fun`` and ``jac`` with a one-point cache (IPOPT asks for both at the same x)."""

    def __init__(self, fun, jac, fun_and_jac):
        self.fun, self.jac, self.fun_and_jac = fun, jac, fun_and_jac
        self._x = None
        self._f = self._j = None

    def _refresh(self, x: np.ndarray, need_jac: bool) -> None:
        if self._x is not None and np.array_equal(x, self._x) and (self._j is not None or not need_jac):
            return
        if self.fun_and_jac is not None:
            f, j = self.fun_and_jac(x)
        else:
            f = self.fun(x)
            j = self.jac(x) if need_jac else None
        self._x, self._f, self._j = x.copy(), np.asarray(f, dtype=float).ravel(), None if j is None else np.asarray(j, dtype=float)

    def value(self, x):
        self._refresh(x, need_jac=False)
        return self._f

    def jacobian(self, x):
        self._refresh(x, need_jac=True)
        return self._j


class _JacobianCallback(ca.Callback):
    def __init__(self, name, evaluator, n_in, n_out, opts, zero_curvature=False):
        ca.Callback.__init__(self)
        self.evaluator, self.n_in_, self.n_out_ = evaluator, n_in, n_out
        self.zero_curvature = zero_curvature
        self.construct(name, opts)

    def has_jacobian(self, *args):
        return self.zero_curvature

    def get_jacobian(self, name, inames, onames, opts):
        # Second derivatives declared structurally zero (constraint curvature neglected).
        x = ca.SX.sym("x", self.n_in_)
        y = ca.SX.sym("y", self.n_out_)
        j = ca.SX.sym("j", self.n_out_, self.n_in_)
        nj = self.n_out_ * self.n_in_
        zeros = [ca.SX(ca.Sparsity(nj, self.n_in_)), ca.SX(ca.Sparsity(nj, self.n_out_))]
        return ca.Function(name, [x, y, j], zeros, inames, onames, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_in_, 1) if i == 0 else ca.Sparsity.dense(self.n_out_, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.n_out_, self.n_in_)

    def eval(self, arg):
        return [ca.DM(self.evaluator.jacobian(np.asarray(arg[0], dtype=float).ravel()))]


class NumericCallback(ca.Callback):
    """``x (n_in,) -> f(x) (n_out,)`` as a CasADi function with a user Jacobian.

    It has no Hessian: an NLP containing it must use IPOPT's
    ``hessian_approximation="limited-memory"``, unless ``zero_curvature`` is
    set, which declares its second derivatives zero (the constraint's
    curvature is neglected in the Lagrangian Hessian, as in Gauss-Newton),
    so the rest of the NLP keeps its exact Hessian. The Jacobian callback is
    kept as an attribute so it is not garbage-collected while CasADi uses it.
    """

    def __init__(self, name: str, n_in: int, n_out: int, fun=None, jac=None, fun_and_jac=None, opts=None,
                 zero_curvature: bool = False):
        ca.Callback.__init__(self)
        self.zero_curvature = bool(zero_curvature)
        if fun_and_jac is None and (fun is None or jac is None):
            raise InvalidInputError("NumericCallback needs fun and jac, or fun_and_jac")
        self.evaluator = _Evaluator(fun, jac, fun_and_jac)
        self.n_in_, self.n_out_ = int(n_in), int(n_out)
        self._jac_cb = None
        self.construct(name, dict(opts or {}))

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_in_, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.n_out_, 1)

    def eval(self, arg):
        return [ca.DM(self.evaluator.value(np.asarray(arg[0], dtype=float).ravel()))]

    @property
    def jacobian_callback(self):
        """The Jacobian callback CasADi asked for (``None`` before its first use)."""
        return self._jac_cb

    def has_jacobian(self, *args):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac_cb = _JacobianCallback(name, self.evaluator, self.n_in_, self.n_out_, opts, self.zero_curvature)
        return self._jac_cb


class NumericConstraint(Constraint):
    """``lb <= fun(x) <= ub`` with ``fun`` a numpy function and ``jac`` its Jacobian ``(n_out, n_in)``.

    Either pass ``fun`` and ``jac``, or ``fun_and_jac(x) -> (f, J)`` when both
    come from one computation (e.g. collision distances and their gradients).
    With ``zero_curvature`` the NLP keeps IPOPT's exact Hessian of everything
    else (see :class:`NumericCallback`); otherwise it switches to limited memory.
    """

    def __init__(self, n_in: int, n_out: int, lb, ub, fun: Callable | None = None, jac: Callable | None = None,
                 fun_and_jac: Callable | None = None, name: str = "numeric", zero_curvature: bool = False):
        self.name = name
        self.exact_hessian = bool(zero_curvature)
        self.callback = NumericCallback(name, n_in, n_out, fun, jac, fun_and_jac, zero_curvature=zero_curvature)
        self.lb = np.broadcast_to(np.asarray(lb, dtype=float), (int(n_out),)).copy()
        self.ub = np.broadcast_to(np.asarray(ub, dtype=float), (int(n_out),)).copy()

    def rows(self, x):
        return ConstraintRows(self.callback(x), self.lb, self.ub)

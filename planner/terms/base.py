"""The interface every term of ``log p̃(x)`` implements."""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

__all__ = ["Term"]


class Term(ABC):
    """One additive term of the unnormalised log target ``log p̃(x) = Σ_t term_t(x; p_t)``.

    A term yields a CasADi expression of the query point ``x`` and of its own
    numeric parameters ``p`` (e.g. the policy's mixture parameters). Keeping
    the parameters symbolic lets a planner build its NLP once and reuse it
    after every refit: only :meth:`parameters` changes.

    Subclasses implement :meth:`expression`; those with parameters also
    override :attr:`n_params` and :meth:`parameters`. A costly term may also
    override :meth:`batch_expression` with a vectorised form of the same formula.
    """

    #: short name used in breakdowns and JSON.
    name: str = "term"

    @property
    def input_dim(self) -> int | None:
        """The dimension of the points this term is defined on (``None``: any)."""
        return None

    @property
    def n_params(self) -> int:
        """Length of the parameter vector this term reads."""
        return 0

    def parameters(self) -> np.ndarray:
        """Current numeric values of the parameters, ``(n_params,)``."""
        return np.zeros(0)

    @abstractmethod
    def expression(self, x: ca.SX, p: ca.SX) -> ca.SX:
        """The term as a scalar CasADi expression of ``x (Dx,)`` and ``p (n_params,)``."""

    def batch_expression(self, X: ca.MX, p: ca.MX) -> ca.MX:
        """The term at every column of ``X (Dx, N)``, a ``(1, N)`` row.

        Default: :meth:`expression` as an SX function mapped over the columns.
        """
        x = ca.SX.sym("x", X.shape[0])
        ps = ca.SX.sym("p", self.n_params)
        fn = ca.Function(f"{self.name}_point", [x, ps], [self.expression(x, ps)])
        return fn.map(X.shape[1])(X, p)

    def value_and_gradient(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(values (N,), ∇_x (Dx, N))`` of the term at the columns of ``X (Dx, N)`` (numpy in and out).

        Default: :meth:`batch_expression` and its CasADi gradient, one function
        per batch size (built on first use). A term with a closed form overrides it.
        """
        X = np.asarray(X, dtype=float)
        key = X.shape
        cache = self.__dict__.setdefault("_value_and_gradient_fns", {})
        if key not in cache:
            Xs = ca.MX.sym("X", *key)
            ps = ca.MX.sym("p", self.n_params)
            row = self.batch_expression(Xs, ps)
            cache[key] = ca.Function(f"{self.name}_value_and_gradient", [Xs, ps], [row, ca.gradient(ca.sum2(row), Xs)])
        value, grad = cache[key](X, np.asarray(p, dtype=float).reshape(-1))
        return np.asarray(value, dtype=float).reshape(-1), np.asarray(grad, dtype=float).reshape(key)

    def value_gradient_hessian(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(values (N,), ∇_x (Dx, N), ∇²_x (Dx, Dx, N))`` at the columns of ``X (Dx, N)`` (numpy).

        Default: CasADi's Hessian of :meth:`expression` at one point, mapped over the
        columns (one function per batch size, built on first use). A term with a
        closed form overrides it.
        """
        X = np.asarray(X, dtype=float)
        dx, n = X.shape
        cache = self.__dict__.setdefault("_value_gradient_hessian_fns", {})
        if n not in cache:
            x = ca.SX.sym("x", dx)
            ps = ca.SX.sym("p", self.n_params)
            expr = self.expression(x, ps)
            hess, grad = ca.hessian(expr, x)
            point = ca.Function("term_fgh", [x, ps], [expr, grad, ca.reshape(hess, dx * dx, 1)])
            cache[n] = point.map(n)
        value, grad, hess = cache[n](X, np.asarray(p, dtype=float).reshape(-1))
        return (np.asarray(value, dtype=float).reshape(-1), np.asarray(grad, dtype=float).reshape(dx, n),
                np.asarray(hess, dtype=float).reshape(dx, dx, n, order="F"))

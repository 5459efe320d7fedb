"""NLP functions for IPOPT (through ``casadi.nlpsol``) as CasADi callbacks on numpy closed forms.

* :class:`ObjectiveCallback` — ``f(x; p)`` and, through :meth:`~ObjectiveCallback.get_jacobian`
  (:class:`_GradientCallback`), ``∇_x f`` from one ``fg(x, p) -> (f, ∇f)`` call, cached for the
  point IPOPT asks both at;
* :class:`HessianCallback` — ``x -> H(x; p)`` with a fixed sparsity from a numpy function, for a
  ``hess_lag``.

The numeric parameters ``p`` (a policy's ~10³ numbers, fixed during a solve) are not NLP
parameters, which CasADi would convert on every call, but held in :class:`Parameters`, set by
the caller before each solve.

Used by the exact-Hessian q fit (:class:`planner.qfit.ReverseKLFit`: the KL in closed form and
its chain-rule Hessian) and the multi-start (:class:`planner.multistart.MultiStartSolver`: the
target's numpy values, gradients and Hessians). A callback has no derivatives beyond those
defined here and is not thread-safe: the owner keeps a reference to every callback (and to the
gradient callback CasADi asks for) for the solver's lifetime; parallel solves use processes.
"""

from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

__all__ = ["HessianCallback", "ObjectiveCallback", "Parameters"]


class Parameters:
    """The target's parameters ``p`` of the current fit, read by the callbacks.

    ``p`` is not an NLP parameter: it holds ~10³ numbers for a policy (which CasADi would
    convert on every call) and is fixed during a solve, so the fit sets it here first.
    """

    def __init__(self, n_params: int):
        self.n_params = int(n_params)
        self.value = np.zeros(self.n_params)

    def set(self, p: np.ndarray) -> None:
        """Hold ``p`` (a copy); it must have ``n_params`` finite entries."""
        p = np.asarray(p, dtype=float).ravel()
        if p.size != self.n_params or not np.all(np.isfinite(p)):
            raise InvalidInputError(f"the target's parameters must be {self.n_params} finite numbers, got {p.size}"
                                    + ("" if p.size != self.n_params else " with NaN or infinity"))
        self.value = p.copy()


class _Cache:
    """``fg(x, p)`` at the last ``x`` asked (IPOPT asks for the value and the gradient at the same ``x``)."""

    def __init__(self, fg: Callable[[np.ndarray, np.ndarray], tuple[float, np.ndarray]], params: Parameters):
        self.fg, self.params = fg, params
        self._key: tuple[np.ndarray, np.ndarray] | None = None
        self._value: tuple[float, np.ndarray] | None = None

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        key, p = self._key, self.params.value
        if key is None or key[1] is not p or not np.array_equal(key[0], x):
            f, g = self.fg(x, p)
            self._key, self._value = (x.copy(), p), (float(f), np.asarray(g, dtype=float).reshape(-1))
        return self._value


def _column(arg: ca.DM) -> np.ndarray:
    return np.array(arg.nonzeros())


class _GradientCallback(ca.Callback):
    """``(x, f) -> ∂f/∂x (1, n_x)``."""

    def __init__(self, name: str, cache: _Cache, n_x: int, opts: dict):
        ca.Callback.__init__(self)
        self.cache, self.n_x = cache, n_x
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_x, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.n_x)

    def eval(self, arg):
        _, g = self.cache(_column(arg[0]))
        return [ca.DM(g[None, :])]


class _PointCallback(ca.Callback):
    """A callback of one dense point ``x (n_x,)`` with one output of sparsity :attr:`out_sparsity`."""

    out_sparsity: ca.Sparsity

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_x, 1)

    def get_sparsity_out(self, i):
        return self.out_sparsity


class ObjectiveCallback(_PointCallback):
    """``x (n_x,) -> f(x; p)`` with its gradient from the same ``fg`` call (``p`` from ``params``).

    Args:
        fg: ``(x, p) -> (f, ∇_x f)`` in numpy.
        n_x: Length of ``x``.
        params: The current ``p``.
        name: The function's name.
    """

    def __init__(self, fg: Callable[[np.ndarray, np.ndarray], tuple[float, np.ndarray]], n_x: int, params: Parameters,
                 name: str):
        ca.Callback.__init__(self)
        self.cache = _Cache(fg, params)
        self.n_x, self.out_sparsity = int(n_x), ca.Sparsity.dense(1, 1)
        #: The gradient callback CasADi asked for (kept alive here).
        self.gradient_callback: _GradientCallback | None = None
        self.construct(name, {})

    def eval(self, arg):
        f, _ = self.cache(_column(arg[0]))
        return [ca.DM(f)]

    def has_jacobian(self, *args):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self.gradient_callback = _GradientCallback(name, self.cache, self.n_x, opts)
        return self.gradient_callback


class HessianCallback(_PointCallback):
    """``x (n_x,) -> H(x; p)`` with the fixed sparsity ``sparsity`` (e.g. an upper triangle, for a ``hess_lag``).

    Args:
        fn: ``(x, p) -> H``: a ``casadi.DM`` with exactly ``sparsity``, or a dense numpy
            ``(n, m)`` array (projected onto ``sparsity``).
        n_x: Length of ``x``.
        params: The current ``p``.
        sparsity: The output's sparsity pattern.
        name: The function's name.
    """

    def __init__(self, fn: Callable, n_x: int, params: Parameters, sparsity: ca.Sparsity, name: str):
        ca.Callback.__init__(self)
        self.fn, self.params, self.out_sparsity = fn, params, sparsity
        self.n_x = int(n_x)
        rows, cols = sparsity.get_triplet()
        #: column-major positions of the pattern's nonzeros in a dense matrix of its shape
        self._index = np.asarray(cols, dtype=int) * sparsity.size1() + np.asarray(rows, dtype=int)
        self.construct(name, {})

    def eval(self, arg):
        out = self.fn(_column(arg[0]), self.params.value)
        if isinstance(out, ca.DM):
            return [out]
        return [ca.DM(self.out_sparsity, np.asarray(out, dtype=float).ravel(order="F")[self._index])]

"""A term evaluated at a feature map of the query variable: ``t(φ(x))``."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .base import Term

__all__ = ["MappedTerm"]


class MappedTerm(Term):
    """``t(φ(x); p)``: the term ``t`` on the features ``φ(x)`` of the query variable.

    The query variable stays ``x`` (e.g. the arm's joint configuration ``q``)
    while ``t`` is defined on features (e.g. the information density of a
    task-space policy on the cup pose ``φ(q)``, or a region prior on it). The
    chain rule is CasADi's: gradients and Hessians of the mapped term are exact.

    Args:
        term: the term on features; its parameters are this term's.
        feature_map: a ``casadi.Function`` ``x (Dx) -> φ (Dφ)`` with one input and one output.
        name: the breakdown name (default ``"<term>@features"``).
    """

    def __init__(self, term: Term, feature_map: ca.Function, name: str | None = None):
        if not isinstance(term, Term):
            raise InvalidInputError(f"term must be a planner Term, got {type(term).__name__}")
        if not isinstance(feature_map, ca.Function) or feature_map.n_in() != 1 or feature_map.n_out() != 1:
            raise InvalidInputError("feature_map must be a casadi.Function with one input and one output")
        if feature_map.size2_in(0) != 1 or feature_map.size2_out(0) != 1:
            raise InvalidInputError("feature_map must map a column vector to a column vector")
        self.term = term
        self.feature_map = feature_map
        self.n_inputs = int(feature_map.size1_in(0))
        self.n_features = int(feature_map.size1_out(0))
        if term.input_dim is not None and term.input_dim != self.n_features:
            raise InvalidInputError(
                f"term {term.name!r} is defined on {term.input_dim}-dimensional points, "
                f"the feature map gives {self.n_features}")
        self.name = name or f"{term.name}@features"
        self._maps: dict[int, ca.Function] = {}
        x = ca.SX.sym("x", self.n_inputs)
        phi = feature_map(x)
        self._with_jacobian = ca.Function("features_and_jacobian", [x], [phi, ca.jacobian(phi, x)])
        self._jacobian_maps: dict[int, ca.Function] = {}

    @property
    def input_dim(self) -> int:
        return self.n_inputs

    @property
    def n_params(self) -> int:
        return self.term.n_params

    def parameters(self):
        return self.term.parameters()

    def expression(self, x, p):
        return self.term.expression(self.feature_map(x), p)

    def batch_expression(self, X, p):
        n = int(X.shape[1])
        if n not in self._maps:
            self._maps[n] = self.feature_map.map(n)
        return self.term.batch_expression(self._maps[n](X), p)

    def value_and_gradient(self, X, p):
        """``t(φ(x))`` and ``∇_x = J_φ(x)ᵀ ∇_φ t`` at the columns of ``X (Dx, N)``: the term's own
        :meth:`~planner.terms.base.Term.value_and_gradient` on the features, chained through CasADi's ``J_φ``."""
        X = np.asarray(X, dtype=float)
        n = X.shape[1]
        if n not in self._jacobian_maps:
            self._jacobian_maps[n] = self._with_jacobian.map(n)
        phi, jac = (np.asarray(v, dtype=float) for v in self._jacobian_maps[n](X))
        value, grad_phi = self.term.value_and_gradient(phi, p)
        jac = jac.reshape(self.n_features, n, self.n_inputs)
        return value, np.einsum("fni,fn->in", jac, grad_phi)

    def value_gradient_hessian(self, X, p):
        """``t(φ(x))``, its gradient and ``∇²_x = J_φᵀ ∇²_φ t J_φ + Σ_f (∂t/∂φ_f) ∇²φ_f`` at the columns of
        ``X (Dx, N)``: the term's own :meth:`~planner.terms.base.Term.value_gradient_hessian` on the
        features, chained through CasADi's ``J_φ`` and feature Hessians ``∇²φ_f``."""
        X = np.asarray(X, dtype=float)
        n, nx, nf = X.shape[1], self.n_inputs, self.n_features
        maps = self.__dict__.setdefault("_hessian_maps", {})
        if n not in maps:
            x = ca.SX.sym("x", nx)
            phi = self.feature_map(x)
            hessians = ca.vertcat(*[ca.hessian(phi[f], x)[0] for f in range(nf)])
            maps[n] = ca.Function("features_derivatives", [x], [phi, ca.jacobian(phi, x), hessians]).map(n)
        phi, jac, hphi = (np.asarray(v, dtype=float) for v in maps[n](X))
        value, grad_phi, hess_phi = self.term.value_gradient_hessian(phi, p)
        jac = jac.reshape(nf, n, nx)
        hphi = hphi.reshape(nf, nx, n, nx)
        grad = np.einsum("fni,fn->in", jac, grad_phi)
        hess = np.einsum("fni,fgn,gnj->ijn", jac, hess_phi, jac) + np.einsum("fn,finj->ijn", grad_phi, hphi)
        return value, grad, hess

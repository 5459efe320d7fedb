"""Independent references shared by the planner tests: CasADi's own derivatives of a term, the exact box distance, the q fit's objective by plain Monte Carlo."""

from __future__ import annotations

import casadi as ca
import numpy as np


def casadi_value_and_gradient(term, X):
    """The term's CasADi batch expression and CasADi's reverse-mode gradient (the path the closed form replaced)."""
    Xs, ps = ca.MX.sym("X", *X.shape), ca.MX.sym("p", term.n_params)
    row = term.batch_expression(Xs, ps)
    value, grad = ca.Function("ref", [Xs, ps], [row, ca.gradient(ca.sum2(row), Xs)])(X, term.parameters())
    return np.asarray(value).ravel(), np.asarray(grad)


def casadi_hessians(term, X):
    """CasADi's Hessian of the term's batch expression at each column (the reference for the closed forms)."""
    d = X.shape[0]
    xs, ps = ca.SX.sym("x", d), ca.SX.sym("p", term.n_params)
    hess = ca.Function("ref_h", [xs, ps], [ca.hessian(term.batch_expression(xs, ps), xs)[0]])
    return np.stack([np.asarray(hess(X[:, i], term.parameters())) for i in range(X.shape[1])], axis=-1)


def exact_box_sdf(X, c, h):
    q = np.abs(X - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def numpy_kl(q, eps: np.ndarray, log_target) -> float:
    """Σ_m π_m (1/N) Σ_n [log q(x_mn) - log p̃(x_mn)], x_mn = μ_m + chol(Σ_m) ε_mn."""
    total = 0.0
    for m in range(len(q.weights)):
        chol = np.linalg.cholesky(q.covariances[m])
        x = q.means[m] + eps[m] @ chol.T
        total += q.weights[m] * np.mean(q.logpdf(x) - log_target(x))
    return float(total)

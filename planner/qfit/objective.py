"""The fixed-draw estimate of ``KL(q || p̃)`` as a CasADi function, and its exact Hessian by the chain rule."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .layout import LOG_2PI, Layout

__all__ = ["mixture_terms", "point_fgh", "surrogate_hessian"]


def _lse(terms: list[ca.SX]) -> ca.SX:
    """log Σ exp(terms), shifted by the maximum (exact value and derivatives)."""
    top = terms[0]
    for t in terms[1:]:
        top = ca.fmax(top, t)
    acc = 0
    for t in terms:
        acc = acc + ca.exp(t - top)
    return top + ca.log(acc)


def mixture_terms(layout: Layout, eps: np.ndarray) -> ca.Function:
    """SX function ``w -> (X (D × K·N), coef (1 × K·N), E_q log q estimate)``.

    ``coef_mn = π_m / N`` so that ``Σ coef · f(X)`` is the cross term, and the
    third output is ``Σ_m π_m (1/N) Σ_n log q(x_mn)``. The own-component term
    uses ``L_m^{-1}(x_mn - μ_m) = ε_mn`` exactly.
    """
    d, k = layout.dim, layout.k
    n = eps.shape[2]
    w = ca.SX.sym("w", layout.n_w)
    means = [w[layout.means][m * d : (m + 1) * d] for m in range(k)]
    chol = w[layout.chol]
    rows, cols = np.tril_indices(d, -1)
    log_diag, inv_diag, lower = [], [], []
    for m in range(k):
        block = chol[m * layout.tri : (m + 1) * layout.tri]
        log_diag.append(block[:d])
        inv_diag.append([ca.exp(-block[i]) for i in range(d)])
        lm = ca.SX.zeros(d, d)
        for i in range(d):
            lm[i, i] = ca.exp(block[i])
        for t, (i, j) in enumerate(zip(rows, cols)):
            lm[int(i), int(j)] = block[d + t]
        lower.append(lm)
    logits = w[layout.logits]
    log_pi = logits - _lse([logits[m] for m in range(k)])
    pi = ca.exp(log_pi)

    # Log-normaliser of each component: -Σ log L_ii - D/2 log 2π.
    log_norm = [-ca.sum1(log_diag[j]) - 0.5 * d * LOG_2PI for j in range(k)]
    points, coefs = [], []
    expected_log_q = 0
    for m in range(k):
        xs = ca.repmat(means[m], 1, n) + ca.mtimes(lower[m], ca.DM(eps[m]))
        points.append(xs)
        coefs.append(ca.repmat(pi[m] / n, 1, n))
        own_sq = np.sum(eps[m] ** 2, axis=0)
        # log q(x_mn) = own_mn + log(1 + Σ_{j≠m} exp(t_jmn - own_mn)), where
        # own_mn = log π_m + log N(x_mn | μ_m, Σ_m) = log π_m + log_norm_m - ½|ε_mn|²
        # and t_jmn - own_mn = (logit_j - logit_m) + (log_norm_j - log_norm_m)
        #                      - ½ |L_j⁻¹(x_mn - μ_j)|² + ½ |ε_mn|².
        row_sum = n * (log_pi[m] + log_norm[m]) - 0.5 * float(np.sum(own_sq))
        offsets = {j: logits[j] - logits[m] + log_norm[j] - log_norm[m] for j in range(k) if j != m}
        for c in range(n if k > 1 else 0):
            x = xs[:, c]
            acc_exp = 0
            for j, offset in offsets.items():
                # Forward substitution L_j z = x - μ_j.
                r = x - means[j]
                z: list[ca.SX] = []
                quad = 0
                for i in range(d):
                    acc = r[i]
                    for jj in range(i):
                        acc = acc - lower[j][i, jj] * z[jj]
                    zi = acc * inv_diag[j][i]
                    z.append(zi)
                    quad = quad + zi * zi
                # Within the std bounds the exponent stays far below overflow
                # (|logit_j - logit_m| <= 30, D·log(max_std/min_std), ½|ε|²).
                acc_exp = acc_exp + ca.exp(offset - 0.5 * quad + 0.5 * float(own_sq[c]))
            row_sum = row_sum + ca.log1p(acc_exp)
        expected_log_q = expected_log_q + pi[m] / n * row_sum
    return ca.Function(
        "qfit_mixture_terms",
        [w],
        [ca.horzcat(*points), ca.horzcat(*coefs), expected_log_q],
        ["w"],
        ["X", "coef", "elogq"],
    )


def surrogate_hessian(terms: ca.Function, layout: Layout, n_points: int) -> ca.Function:
    """The exact Hessian of the fixed-draw KL by the chain rule, given the target's derivatives at the draws.

    With ``X(w)`` the draws, ``c(w)`` their coefficients and ``f`` the target,
    the objective is ``KL(w) = E_q log q(w) - Σ_c c_c(w) f(X_c(w))``. Its
    Hessian at ``w0`` equals that of the surrogate

        S(w) = E_q log q(w) - Σ_c c_c(w) T_c(X_c(w)),
        T_c(X) = f_c + g_cᵀ (X - X0_c) + ½ (X - X0_c)ᵀ H_c (X - X0_c)

    with ``X0 = X(w0)`` and ``(f_c, g_c, H_c)`` the value, gradient and
    Hessian of ``f`` at ``X0_c`` (``T_c - f = o(|X - X0_c|²)``, so the two
    agree to second order in ``w``). The target's own Hessian is then taken
    once per draw in its D coordinates (numpy: :meth:`planner.target.Target.value_gradient_hessian`,
    or :func:`point_fgh`), and only the cheap surrogate is differentiated twice in the
    K(D + D(D+1)/2 + 1) mixture parameters — instead of the whole mapped target in every one of them.

    Returns ``(w, X0 (D, n), f0 (1, n), g0 (D, n), h0 (D·D, n)) -> triu(∇²_w S)`` (SX, evaluated at ``w = w0``).
    """
    d = layout.dim
    w = ca.SX.sym("w", layout.n_w)
    x0 = ca.SX.sym("x0", d, n_points)
    f0 = ca.SX.sym("f0", 1, n_points)
    g0 = ca.SX.sym("g0", d, n_points)
    h0 = ca.SX.sym("h0", d * d, n_points)
    points, coef, elogq = terms(w)
    surrogate = elogq
    for c in range(n_points):
        dx = points[:, c] - x0[:, c]
        hc = ca.reshape(h0[:, c], d, d)
        taylor = f0[0, c] + ca.dot(g0[:, c], dx) + 0.5 * ca.dot(dx, ca.mtimes(hc, dx))
        surrogate = surrogate - coef[0, c] * taylor
    return ca.Function("qfit_surrogate_hess", [w, x0, f0, g0, h0], [ca.triu(ca.hessian(surrogate, w)[0])])


def point_fgh(log_target: ca.Function, dim: int, n_params: int, n_points: int) -> ca.Function:
    """``(X (D, n), p) -> (f (1, n), ∇f (D, n), ∇²f (D·D, n))``: CasADi's derivatives of a point target, mapped.

    Raises:
        RuntimeError: CasADi cannot form the second derivatives (e.g. a Callback inside).
    """
    x = ca.SX.sym("x", dim)
    p = ca.SX.sym("p", n_params)
    fx = log_target(x, p) if log_target.n_in() == 2 else log_target(x)
    hess_x, grad_x = ca.hessian(fx, x)
    return ca.Function("qfit_target_fgh", [x, p], [fx, grad_x, ca.reshape(hess_x, dim * dim, 1)]).map(n_points)

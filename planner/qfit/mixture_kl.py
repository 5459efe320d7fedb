"""The fixed-draw estimate of ``KL(q || p̃)`` and its gradient in closed form (numpy, batched over draws and components)."""

from __future__ import annotations

import numpy as np

from models._validation import logsumexp

from .layout import LOG_2PI, Layout

__all__ = ["MixtureKL"]


class MixtureKL:
    """``KL(w) = Σ_m π_m (1/N) Σ_n [log q(x_mn) - f(x_mn)]`` and ``∇_w KL`` for the fixed draws ``ε`` (math.md §7).

    With ``x_mn = μ_m + L_m ε_mn`` (``L_m`` lower triangular, diagonal
    ``exp(a_m)``), ``π = softmax(logits)``, ``c_mn = π_m / N`` and, for every
    component ``j`` and draw ``(m, n)``,

        z_jmn = L_j⁻¹ (x_mn - μ_j)                (z_mmn = ε_mn exactly)
        t_jmn = log π_j - Σ_i a_j,i - D/2 log 2π - ½ |z_jmn|²
        log q(x_mn) = logsumexp_j t_jmn,   r_jmn = softmax_j t_jmn

    the gradient is, with ``u_jmn = c_mn r_jmn L_j⁻ᵀ z_jmn`` (zero for ``j = m``,
    whose ``z`` does not depend on ``w``), ``s_j = Σ_mn c_mn r_jmn``,
    ``E_m = (1/N) Σ_n (log q(x_mn) - f_mn)`` and ``G_mn = -Σ_j u_jmn - c_mn ∇f(x_mn)``
    (everything that reaches ``w`` through the point ``x_mn``):

        ∂KL/∂μ_j   = Σ_n G_jn + Σ_mn u_jmn
        ∂KL/∂L_j   = tril(Σ_n G_jn ε_jnᵀ + Σ_mn u_jmn z_jmnᵀ)     (off-diagonal entries as they are,
        ∂KL/∂a_j,i = L_j,ii (∂KL/∂L_j)_ii - s_j                     the diagonal through exp)
        ∂KL/∂logit_k = π_k (E_k - Σ_m π_m E_m) + s_k - π_k

    Args:
        layout: the decision vector's layout.
        eps: the fixed draws ``(K, D, N)``.
    """

    def __init__(self, layout: Layout, eps: np.ndarray):
        self.layout = layout
        self.eps = np.asarray(eps, dtype=float)
        k, d, n = self.eps.shape
        self.k, self.d, self.n = k, d, n
        self._rows, self._cols = np.tril_indices(d, -1)
        #: column (m, n) of the stacked draws belongs to component m
        self._owner = np.repeat(np.arange(k), n)
        self._own_sq = np.sum(self.eps**2, axis=1).reshape(-1)  # |ε_mn|², (K·N,)
        self._own = self._owner[None, :] == np.arange(k)[:, None]  # (K, K·N): j == m
        self._eps_cols = np.transpose(self.eps, (1, 0, 2)).reshape(d, -1)  # ε as the columns of X
        self._own_sq_tiled = np.broadcast_to(self._own_sq[None], (k, k * n))

    def factors(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(means (K, D), L (K, D, D), log-diagonals (K, D), logits (K,))`` of ``w``."""
        lay, k, d = self.layout, self.k, self.d
        means = w[lay.means].reshape(k, d)
        chol = w[lay.chol].reshape(k, lay.tri)
        lower = np.zeros((k, d, d))
        lower[:, np.arange(d), np.arange(d)] = np.exp(chol[:, :d])
        lower[:, self._rows, self._cols] = chol[:, d:]
        return means, lower, chol[:, :d], w[lay.logits]

    def points(self, w: np.ndarray) -> np.ndarray:
        """The draws ``X (D, K·N)``: column ``m·N + n`` is ``x_mn = μ_m + L_m ε_mn``."""
        means, lower, _, _ = self.factors(w)
        xs = means[:, :, None] + np.einsum("kij,kjn->kin", lower, self.eps)
        return np.transpose(xs, (1, 0, 2)).reshape(self.d, self.k * self.n)

    def _log_q_terms(self, w: np.ndarray, X: np.ndarray):
        means, lower, log_diag, logits = self.factors(w)
        d = self.d
        log_pi = logits - logsumexp(logits)
        # L_j⁻¹ of every component at once (triangular, D ≤ a few dozen): z_j = L_j⁻¹ (x - μ_j).
        inv = np.linalg.inv(lower)
        z = np.einsum("jde,en->jdn", inv, X) - np.einsum("jde,je->jd", inv, means)[:, :, None]
        own = self._own
        z[:, :, :] = np.where(own[:, None, :], self._eps_cols[None], z)
        sq = np.einsum("jdn,jdn->jn", z, z)
        sq[own] = self._own_sq_tiled[own]
        t = (log_pi - np.sum(log_diag, axis=1) - 0.5 * d * LOG_2PI)[:, None] - 0.5 * sq
        log_q = logsumexp(t, axis=0)
        return means, inv, log_pi, z, own, t, log_q

    def value(self, w: np.ndarray, f: np.ndarray) -> float:
        """``KL(w)`` given the target's values ``f (K·N,)`` at :meth:`points`."""
        X = self.points(w)
        _, _, log_pi, _, _, _, log_q = self._log_q_terms(w, X)
        pi = np.exp(log_pi)
        return float(np.sum(np.repeat(pi / self.n, self.n) * (log_q - f)))

    def value_and_gradient(self, w: np.ndarray, f: np.ndarray, g: np.ndarray) -> tuple[float, np.ndarray]:
        """``(KL(w), ∇_w KL)`` given the target's values ``f (K·N,)`` and gradients ``g (D, K·N)`` at :meth:`points`."""
        lay, k, d, n = self.layout, self.k, self.d, self.n
        X = self.points(w)
        means, inv, log_pi, z, own, t, log_q = self._log_q_terms(w, X)
        pi = np.exp(log_pi)
        c = np.repeat(pi / n, n)  # (K·N,)
        diff = log_q - f
        kl = float(np.sum(c * diff))
        r = np.exp(t - log_q[None])  # responsibilities (K, K·N)
        cr = c[None] * r
        cr_other = np.where(own, 0.0, cr)
        v = z * cr_other[:, None, :]  # c r z, (K, D, K·N)
        u = np.einsum("jed,jen->jdn", inv, v)  # L_j⁻ᵀ v_j
        G = -np.sum(u, axis=0) - c[None] * g  # (D, K·N)
        Gk = G.reshape(d, k, n)
        eps = self.eps
        d_mu = np.sum(Gk, axis=2).T + np.sum(u, axis=2)  # (K, D)
        d_L = np.einsum("dkn,ken->kde", Gk, eps) + np.einsum("jdc,jec->jde", u, z)
        s = np.sum(cr, axis=1)  # (K,)
        diag = np.arange(d)
        d_a = np.exp(self.factors(w)[2]) * d_L[:, diag, diag] - s[:, None]
        e_m = diff.reshape(k, n).mean(axis=1)
        d_logits = pi * (e_m - np.dot(pi, e_m)) + s - pi
        grad = np.empty(lay.n_w)
        grad[lay.means] = d_mu.reshape(-1)
        chol = np.empty((k, lay.tri))
        chol[:, :d] = d_a
        chol[:, d:] = d_L[:, self._rows, self._cols]
        grad[lay.chol] = chol.reshape(-1)
        grad[lay.logits] = d_logits
        return kl, grad


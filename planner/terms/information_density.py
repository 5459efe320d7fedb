"""``H2(p_part(u | x))``: the quadratic Rényi entropy of the BGMM policy as a CasADi expression."""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.special import gammaln

from models.conditioning import EPISTEMIC_JITTER, PARTS
from models.errors import InvalidInputError, NotFittedError

from .base import Term

__all__ = ["InformationDensity", "PADDED_LOG_WEIGHT"]

#: Gate constant of a padding component: ``exp(-1e3)`` is an exact zero weight
#: in double precision, while every quantity stays finite (no NaN gradients).
PADDED_LOG_WEIGHT = -1.0e3


class InformationDensity(Term):
    """``H2(p_part(u | x))`` of a fitted :class:`models.BGMMPolicy` (math.md §2–5b).

    For each component ``k`` (``Dx`` states, ``Du`` actions)::

        δ²_k(x) = |L_k⁻¹ (x - m^i_k)|²                        (S^ii_k = L_k L_kᵀ)
        log w_k  ∝ log π_k + log St(x | m^i_k, S^ii_k, ν'_k)
        μ_k(x)   = m^o_k + G_k (x - m^i_k)                    (G_k = S^oi (S^ii)⁻¹)
        s_k(x)   = ν_c/(ν_c - 2) · f_k(x),   ν_c = ν'_k + Dx
        f_k      = δ²/(ν'+Dx) + jitter (epistemic) | ν'/(ν'+Dx) (aleatoric) | (ν'+δ²)/(ν'+Dx) (total)

    and the moment-matched mixture ``Σ_k w_k N(μ_k, s_k S_s,k)`` has
    ``H2 = -log Σ_{i≤j} (2 - [i=j]) w_i w_j N(μ_i | μ_j, s_i S_s,i + s_j S_s,j)``, with
    the pair eigenbases of math.md §5b (``Vᵀ S_s,i V = I``, ``Vᵀ S_s,j V = Λ``)::

        log N = -½ (Du log 2π + log|S_s,i| + Σ_l log(s_i + s_j λ_l) + Σ_l (Vᵀ(μ_i-μ_j))_l² / (s_i + s_j λ_l))

    where ``Vᵀ(μ_i(x) - μ_j(x)) = A_ij x + r_ij`` is affine in ``x`` (see
    :meth:`parameters`). :meth:`batch_expression` evaluates all of it on a
    matrix of points with stacked matrices (one ``(K·Dx, Dx)`` and one
    ``(P·Du, Dx)`` product, ``P = K(K+1)/2`` pairs); :meth:`expression` is the
    same code on one point. :meth:`value_and_gradient` is the same formula in numpy with its
    gradient by a hand-written reverse mode (what the q fit evaluates; a test pins it to
    CasADi's AD of :meth:`batch_expression` to 1e-10).

    The policy's numbers enter as NLP parameters, padded to
    ``policy.n_components`` components with zero weight, so the expression
    is built once and survives refits. The numpy twin of this formula is
    ``models.renyi2(policy.condition(x).moment_matched(part))``; a test pins the
    two together to 1e-10.

    Args:
        policy: a :class:`models.BGMMPolicy` (fitted before :meth:`parameters` is read).
        part: ``"epistemic"`` (the paper's choice), ``"aleatoric"`` or ``"total"``.
        weight: a multiplier on the entropy.
    """

    name = "information_density"

    def __init__(self, policy, part: str = "epistemic", weight: float = 1.0, n_states: int | None = None, n_actions: int | None = None):
        if part not in PARTS:
            raise InvalidInputError(f"part must be one of {PARTS}, got {part!r}")
        self.policy = policy
        self.part = part
        self.weight = float(weight)
        self.n_max = int(policy.n_components)
        fitted = hasattr(policy, "predictive_")
        if not fitted and (n_states is None or n_actions is None):
            raise NotFittedError("InformationDensity needs a fitted policy, or n_states and n_actions")
        self.dx = int(policy.n_states_ if fitted else n_states)
        self.du = int(policy.n_actions_ if fitted else n_actions)
        dx, du, k = self.dx, self.du, self.n_max
        self._pair_a, self._pair_b = (np.asarray(v, dtype=int) for v in np.triu_indices(k))
        n_pairs = self._pair_a.size
        # Blocks of p, in order: gate constants (K), dofs ν' (K), b = L⁻¹ m^i (K·Dx),
        # L⁻¹ stacked (K·Dx × Dx), pair log|S_s,a| (P), λ (P·Du), r (P·Du), A stacked (P·Du × Dx).
        sizes = [k, k, k * dx, k * dx * dx, n_pairs, n_pairs * du, n_pairs * du, n_pairs * du * dx]
        self._blocks = np.concatenate([[0], np.cumsum(sizes)]).astype(int)

    @property
    def input_dim(self) -> int:
        return self.dx

    @property
    def n_params(self) -> int:
        return int(self._blocks[-1])

    def parameters(self) -> np.ndarray:
        """Pack the policy's conditioner into the blocks of :meth:`expression` (matrices column-major).

        Per pair ``(a, b)`` (``a <= b`` over the padded index set) the projected
        difference of the conditional means is affine in ``x``:
        ``Vᵀ(μ_a(x) - μ_b(x)) = A_ab x + r_ab`` with ``μ_k(x) = c_k + G_k x``,
        ``c_k = m^o_k - G_k m^i_k``, ``A_ab = Vᵀ(G_a - G_b)``, ``r_ab = Vᵀ(c_a - c_b)``.
        """
        cond = self.policy.conditioner_
        dx, du, kmax = self.dx, self.du, self.n_max
        k = cond.m_in.shape[0]
        if cond.n_inputs != dx or cond.n_outputs != du:
            raise InvalidInputError(
                f"the policy now has Dx={cond.n_inputs}, Du={cond.n_outputs}; this term was built for Dx={dx}, Du={du}"
            )
        if k > kmax:
            raise InvalidInputError(f"the policy has {k} components, more than the {kmax} this term was built for")
        nu = cond.joint_dofs
        gate = np.full(kmax, PADDED_LOG_WEIGHT)
        gate[:k] = (
            cond.log_weights
            + gammaln(0.5 * (nu + dx))
            - gammaln(0.5 * nu)
            - 0.5 * dx * np.log(nu * np.pi)
            - 0.5 * cond.logdet_in
        )
        dofs = np.full(kmax, 3.0)
        dofs[:k] = nu
        linv = np.tile(np.eye(dx), (kmax, 1, 1))
        linv[:k] = cond.chol_in_inv
        b = np.zeros((kmax, dx))
        b[:k] = np.einsum("kij,kj->ki", cond.chol_in_inv, cond.m_in)
        gain = np.zeros((kmax, du, dx))
        gain[:k] = cond.gain
        offset = np.zeros((kmax, du))
        offset[:k] = cond.m_out - np.einsum("kij,kj->ki", cond.gain, cond.m_in)

        n_pairs = self._pair_a.size
        logdet = np.zeros(n_pairs)
        lam = np.ones((n_pairs, du))
        vecs = np.tile(np.eye(du), (n_pairs, 1, 1))
        lookup = {(int(a), int(c)): q for q, (a, c) in enumerate(zip(cond.pairs.i, cond.pairs.j))}
        for q, (a, c) in enumerate(zip(self._pair_a, self._pair_b)):
            if a < k and c < k:
                src = lookup[(int(a), int(c))]
                logdet[q], lam[q], vecs[q] = cond.pairs.logdet_i[src], cond.pairs.eigvals[src], cond.pairs.eigvecs[src]
        vt = np.transpose(vecs, (0, 2, 1))
        a_mat = vt @ (gain[self._pair_a] - gain[self._pair_b])
        r_vec = np.einsum("pij,pj->pi", vt, offset[self._pair_a] - offset[self._pair_b])
        # Stacked matrices (rows: component or pair major), flattened column-major.
        blocks = [gate, dofs, b.ravel(), linv.reshape(kmax * dx, dx).ravel(order="F"),
                  logdet, lam.ravel(), r_vec.ravel(), a_mat.reshape(n_pairs * du, dx).ravel(order="F")]
        return np.concatenate(blocks)

    def expression(self, x, p):
        return self.batch_expression(x, p)

    def value_and_gradient(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H2 (N,), ∇_x H2 (Dx, N))`` at the columns of ``X (Dx, N)``: :meth:`batch_expression` in numpy, reverse mode by hand.

        With ``T = -weight · softmax_pairs(terms)`` (the derivative of the final
        ``-weight · logsumexp``), going back through the same steps:
        ``∂/∂log w_k = Σ_{pairs ∋ k} T`` (twice for ``(k, k)``), ``∂/∂maha = ∂/∂logdet = -½ T``,
        ``∂/∂proj = 2 (∂/∂maha) proj / denom``, ``∂/∂denom = -(∂/∂maha) proj²/denom² + (∂/∂logdet)/denom``,
        ``∂/∂s_a += Σ_l ∂/∂denom_l``, ``∂/∂s_b += Σ_l λ_l ∂/∂denom_l``,
        ``∂/∂gates = ∂/∂log w - softmax(gates) Σ_k ∂/∂log w_k``,
        ``∂/∂δ² = -½ (ν' + Dx)/(ν' + δ²) ∂/∂gates + ∂/∂s · ds/dδ²`` (``1/(ν_c - 2)`` for the epistemic
        and total parts, 0 for the aleatoric), ``∂/∂y = 2 y ∂/∂δ²`` and
        ``∇_x = L⁻ᵀ ∂/∂y + Aᵀ ∂/∂proj``.
        """
        return self._value_and_gradient(np.asarray(X, dtype=float), p)

    def value_gradient_hessian(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(H2 (N,), ∇_x H2 (Dx, N), ∇²_x H2 (Dx, Dx, N))``: :meth:`value_and_gradient` and its complex step.

        The gradient code is complex-analytic in ``x`` (its only non-analytic step, the
        log-sum-exp shift, uses the real part and cancels exactly), so for a real step
        ``h`` and the unit vector ``e_k``

            ∇²H2 e_k = Im ∇H2(x + i h e_k) / h + O(h² |∇⁴H2|)

        with no difference of nearby numbers (Squire & Trapp 1998; Martins, Sturdza &
        Alonso 2003): at ``h = 1e-30`` the truncation is far below rounding, so this is the
        exact Hessian to rounding, like forward-mode AD on the hand-written reverse mode.
        All ``Dx`` directions of all points run as one complex batch of ``Dx·N`` columns.
        A test pins it to CasADi's Hessian of :meth:`batch_expression` to 1e-10.
        """
        X = np.asarray(X, dtype=float)
        dx, n = X.shape
        step = 1e-30
        Xc = np.repeat(X, dx, axis=1).astype(complex)  # column n·Dx + k: point n, direction k
        Xc[np.tile(np.arange(dx), n), np.arange(n * dx)] += 1j * step
        value, grad = self._value_and_gradient(Xc, p)
        hess = (grad.imag / step).reshape(dx, n, dx).transpose(0, 2, 1)  # [i, k, n] = ∂²H2/∂x_i∂x_k
        return value.real[::dx], grad.real[:, ::dx], 0.5 * (hess + hess.transpose(1, 0, 2))

    def _active_blocks(self, p: np.ndarray) -> dict:
        """The blocks of ``p`` restricted to the policy's own components and their pairs (cached per ``p``).

        A padding component has gate constant :data:`PADDED_LOG_WEIGHT`; its weight, and the
        weight of every pair it belongs to, is ``exp(-1e3 - ...)``, an exact 0 in double
        precision, so leaving them out changes no value or gradient (only the order of
        additions of exact zeros).
        """
        cached = self.__dict__.get("_blocks_cache")
        if cached is not None and np.array_equal(cached[0], p):
            return cached[1]
        dx, du, kmax = self.dx, self.du, self.n_max
        o = self._blocks
        gate_const = p[o[0] : o[1]]
        comps = np.flatnonzero(gate_const != PADDED_LOG_WEIGHT)
        keep = np.isin(self._pair_a, comps) & np.isin(self._pair_b, comps)
        position = np.full(kmax, -1)
        position[comps] = np.arange(comps.size)
        ia, ib = position[self._pair_a[keep]], position[self._pair_b[keep]]
        comp_rows = (comps[:, None] * dx + np.arange(dx)).reshape(-1)
        pair_rows = (np.flatnonzero(keep)[:, None] * du + np.arange(du)).reshape(-1)
        linv = p[o[3] : o[4]].reshape((kmax * dx, dx), order="F")
        a_mat = p[o[7] : o[8]].reshape((self._pair_a.size * du, dx), order="F")
        rows = np.arange(ia.size * du)
        first, second = np.zeros((comps.size, rows.size)), np.zeros((comps.size, rows.size))
        first[np.repeat(ia, du), rows] = 1.0
        second[np.repeat(ib, du), rows] = 1.0
        blocks = {
            "ia": ia, "ib": ib, "first": first, "second": second,
            "gate": gate_const[comps][:, None], "nu": p[o[1] : o[2]][comps][:, None],
            "b": p[o[2] : o[3]][comp_rows][:, None], "linv": linv[comp_rows],
            "logdet_i": p[o[4] : o[5]][keep][:, None], "lam": p[o[5] : o[6]][pair_rows][:, None],
            "r": p[o[6] : o[7]][pair_rows][:, None], "a_mat": a_mat[pair_rows],
        }
        self._blocks_cache = (p.copy(), blocks)
        return blocks

    def _value_and_gradient(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`value_and_gradient` on real or complex points ``X (Dx, N)`` (complex for the complex step)."""
        p = np.asarray(p, dtype=float).reshape(-1)
        dx, du = self.dx, self.du
        n = X.shape[1]
        blk = self._active_blocks(p)
        ia, ib = blk["ia"], blk["ib"]
        n_pairs, kmax = ia.size, blk["gate"].shape[0]
        gate_const, nu, b, linv = blk["gate"], blk["nu"], blk["b"], blk["linv"]
        logdet_i, lam, r, a_mat = blk["logdet_i"], blk["lam"], blk["r"], blk["a_mat"]

        y = (linv @ X - b).reshape(kmax, dx, n)
        delta2 = np.sum(y * y, axis=1)
        gates = gate_const - 0.5 * (nu + dx) * np.log1p(delta2 / nu)
        nu_c = nu + dx
        if self.part == "epistemic":
            f, df = delta2 / nu_c + EPISTEMIC_JITTER, 1.0 / nu_c
        elif self.part == "aleatoric":
            f, df = np.broadcast_to(nu / nu_c, delta2.shape), 0.0 / nu_c
        else:
            f, df = (nu + delta2) / nu_c, 1.0 / nu_c
        gain = nu_c / (nu_c - 2.0)
        scales = gain * f
        lse_gates, soft_gates = _softmax_rows(gates)
        log_w = gates - lse_gates

        proj = a_mat @ X + r
        ia_rep, ib_rep = np.repeat(ia, du), np.repeat(ib, du)
        denom = scales[ia_rep] + scales[ib_rep] * lam
        ratio = proj / denom
        maha = np.sum((proj * ratio).reshape(n_pairs, du, n), axis=1)
        blocks = denom.reshape(n_pairs, du, n)  # log of products of at most 8 factors, as in batch_expression
        logdet = logdet_i + sum(np.log(np.prod(blocks[:, i : i + 8], axis=1)) for i in range(0, du, 8))
        lognorm = -0.5 * (du * np.log(2 * np.pi) + logdet + maha)
        mult = np.where(ia == ib, 0.0, np.log(2.0))[:, None]
        terms = log_w[ia] + log_w[ib] + mult + lognorm
        lse_terms, soft_terms = _softmax_rows(terms)
        value = -self.weight * lse_terms

        t_bar = -self.weight * soft_terms  # (P, N)
        first, second = blk["first"], blk["second"]
        lw_bar = (first[:, ::du] + second[:, ::du]) @ t_bar
        half = np.repeat(-0.5 * t_bar, du, axis=0)  # ∂/∂maha = ∂/∂logdet, per row of the pair blocks
        proj_bar = 2.0 * half * ratio
        denom_bar = half * (1.0 - proj * ratio) / denom
        s_bar = first @ denom_bar + second @ (denom_bar * lam)
        gates_bar = lw_bar - soft_gates * np.sum(lw_bar, axis=0)
        delta2_bar = -0.5 * (nu + dx) / (nu + delta2) * gates_bar + s_bar * gain * df
        y_bar = (2.0 * y * delta2_bar[:, None, :]).reshape(kmax * dx, n)
        grad = linv.T @ y_bar + a_mat.T @ proj_bar
        return value, grad

    def batch_expression(self, X, p):
        """``H2`` at every column of ``X (Dx, N)``: a ``(1, N)`` row (SX or MX).

        The same code builds the scalar SX expression of one point (``N = 1``)
        and the vectorised MX expression of a batch, in which every operation
        acts on a whole ``(rows, N)`` matrix — a few hundred MX nodes for any N.
        """
        dx, du, kmax = self.dx, self.du, self.n_max
        n = X.shape[1]
        ia, ib = self._pair_a, self._pair_b
        n_pairs = ia.size
        o = self._blocks
        gate_const, nu = p[o[0] : o[1]], p[o[1] : o[2]]
        b = p[o[2] : o[3]]
        linv = ca.reshape(p[o[3] : o[4]], kmax * dx, dx)
        logdet_i, lam, r = p[o[4] : o[5]], p[o[5] : o[6]], p[o[6] : o[7]]
        a_mat = ca.reshape(p[o[7] : o[8]], n_pairs * du, dx)

        def rows(v):  # a column repeated over the N points
            return v if n == 1 else ca.repmat(v, 1, n)

        def block_sums(m, size, count):  # (count·size, N) -> (count, N): sums of consecutive rows
            return ca.reshape(ca.sum1(ca.reshape(m, size, count * n)), count, n)

        def block_log_sums(m, size, count):  # (count·size, N) -> (count, N): Σ log of consecutive rows
            # The log of products of at most 8 factors instead of `size` logs (the logs were
            # most of the cost). Every factor is >= the jitter 1e-9 and far below 1e38 for any
            # point of a bounded region, so a product of 8 stays inside the double range.
            blocks = ca.reshape(m, size, count * n)
            total = 0
            for start in range(0, size, 8):
                prod = blocks[start, :]
                for i in range(start + 1, min(start + 8, size)):
                    prod = prod * blocks[i, :]
                total = total + ca.log(prod)
            return ca.reshape(total, count, n)

        y = ca.mtimes(linv, X) - rows(b)
        delta2 = block_sums(y * y, dx, kmax)
        nu_n = rows(nu)
        gates = rows(gate_const) - 0.5 * (nu_n + dx) * ca.log1p(delta2 / nu_n)
        nu_c = nu_n + dx
        if self.part == "epistemic":
            f = delta2 / nu_c + EPISTEMIC_JITTER
        elif self.part == "aleatoric":
            f = nu_n / nu_c
        else:
            f = (nu_n + delta2) / nu_c
        scales = nu_c / (nu_c - 2.0) * f
        log_w = gates - ca.repmat(_column_logsumexp(gates, range(kmax)), kmax, 1)

        proj = ca.mtimes(a_mat, X) + rows(r)
        ia_rep, ib_rep = np.repeat(ia, du).tolist(), np.repeat(ib, du).tolist()
        denom = scales[ia_rep, :] + scales[ib_rep, :] * rows(lam)
        maha = block_sums(proj * proj / denom, du, n_pairs)
        logdet = rows(logdet_i) + block_log_sums(denom, du, n_pairs)
        lognorm = -0.5 * (du * np.log(2 * np.pi) + logdet + maha)
        mult = rows(ca.DM(np.where(ia == ib, 0.0, np.log(2.0))))
        terms = log_w[ia.tolist(), :] + log_w[ib.tolist(), :] + mult + lognorm
        # Shift by the largest diagonal pair: ∫p_a p_b <= (∫p_a² ∫p_b²)^½ bounds every term by it + log 2.
        diagonal = [int(q) for q in np.flatnonzero(ia == ib)]
        return -self.weight * _column_logsumexp(terms, diagonal)


def _softmax_rows(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(log Σ_rows exp(m), softmax over the rows)`` per column (numpy, shifted by the real max; exact for complex ``m``)."""
    top = np.max(m.real, axis=0)
    e = np.exp(m - top)
    total = np.sum(e, axis=0)
    return top + np.log(total), e / total


def _column_logsumexp(m, shift_rows):
    """``log Σ_rows exp(m)`` per column, shifted by the column-wise max over ``shift_rows`` (exact)."""
    shift_rows = list(shift_rows)
    top = m[shift_rows[0], :]
    for i in shift_rows[1:]:
        top = ca.fmax(top, m[i, :])
    return top + ca.log(ca.sum1(ca.exp(m - ca.repmat(top, m.shape[0], 1))))

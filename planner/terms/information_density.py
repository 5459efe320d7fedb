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
        self._comp_size = 2 + dx + dx * dx + du + du * dx
        self._pair_size = 1 + du + du * du
        self._n_pairs = k * (k + 1) // 2

    @property
    def n_params(self) -> int:
        return self.n_max * self._comp_size + self._n_pairs * self._pair_size

    def parameters(self) -> np.ndarray:
        """Pack the policy's conditioner: per component, then per pair (column-major matrices)."""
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
        gate_const = (
            cond.log_weights
            + gammaln(0.5 * (nu + dx))
            - gammaln(0.5 * nu)
            - 0.5 * dx * np.log(nu * np.pi)
            - 0.5 * cond.logdet_in
        )
        comps = np.zeros((kmax, self._comp_size))
        comps[:, 0] = PADDED_LOG_WEIGHT
        comps[:, 1] = 3.0
        eye_x = np.eye(dx).ravel(order="F")
        comps[:, 2 + dx : 2 + dx + dx * dx] = eye_x
        for c in range(k):
            comps[c] = np.concatenate(
                [
                    [gate_const[c], nu[c]],
                    cond.m_in[c],
                    cond.chol_in_inv[c].ravel(order="F"),
                    cond.m_out[c],
                    cond.gain[c].ravel(order="F"),
                ]
            )
        # Pairs over the padded index set, in np.triu_indices(kmax) order.
        pairs = np.zeros((self._n_pairs, self._pair_size))
        pairs[:, 1 : 1 + du] = 1.0
        pairs[:, 1 + du :] = np.eye(du).ravel(order="F")
        lookup = {(int(a), int(b)): p for p, (a, b) in enumerate(zip(cond.pairs.i, cond.pairs.j))}
        for p, (a, b) in enumerate(zip(*np.triu_indices(kmax))):
            if a < k and b < k:
                q = lookup[(int(a), int(b))]
                pairs[p] = np.concatenate(
                    [[cond.pairs.logdet_i[q]], cond.pairs.eigvals[q], cond.pairs.eigvecs[q].ravel(order="F")]
                )
        return np.concatenate([comps.ravel(), pairs.ravel()])

    def expression(self, x, p):
        dx, du, kmax = self.dx, self.du, self.n_max
        cs, ps = self._comp_size, self._pair_size
        gates, means, scales = [], [], []
        for c in range(kmax):
            q = p[c * cs : (c + 1) * cs]
            gate_const, nu = q[0], q[1]
            m_in = q[2 : 2 + dx]
            linv = ca.reshape(q[2 + dx : 2 + dx + dx * dx], dx, dx)
            o = 2 + dx + dx * dx
            m_out = q[o : o + du]
            gain = ca.reshape(q[o + du : o + du + du * dx], du, dx)
            d = x - m_in
            y = ca.mtimes(linv, d)
            delta2 = ca.dot(y, y)
            gates.append(gate_const - 0.5 * (nu + dx) * ca.log1p(delta2 / nu))
            means.append(m_out + ca.mtimes(gain, d))
            nu_c = nu + dx
            if self.part == "epistemic":
                f = delta2 / nu_c + EPISTEMIC_JITTER
            elif self.part == "aleatoric":
                f = nu / nu_c
            else:
                f = (nu + delta2) / nu_c
            scales.append(nu_c / (nu_c - 2.0) * f)
        gates = ca.vertcat(*gates)
        log_w = gates - ca.logsumexp(gates)
        base = kmax * cs
        terms = []
        for pidx, (a, b) in enumerate(zip(*np.triu_indices(kmax))):
            q = p[base + pidx * ps : base + (pidx + 1) * ps]
            logdet_i, lam = q[0], q[1 : 1 + du]
            vecs = ca.reshape(q[1 + du :], du, du)
            proj = ca.mtimes(vecs.T, means[a] - means[b])
            denom = scales[a] + scales[b] * lam
            maha = ca.sum1(proj * proj / denom)
            logdet = logdet_i + ca.sum1(ca.log(denom))
            lognorm = -0.5 * (du * np.log(2 * np.pi) + logdet + maha)
            mult = 0.0 if a == b else np.log(2.0)
            terms.append(log_w[a] + log_w[b] + mult + lognorm)
        return -self.weight * ca.logsumexp(ca.vertcat(*terms))

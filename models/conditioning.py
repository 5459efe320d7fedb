"""Conditioning a Student-t mixture on its input block: the BGMM policy ``p(u | x)``.

Math (math.md §2–4), per component with scale ``S``, dof ``ν'`` and ``Dx`` inputs::

    δ²(x)  = (x - m^i)ᵀ (S^ii)⁻¹ (x - m^i)
    μ(x)   = m^o + S^oi (S^ii)⁻¹ (x - m^i)
    S_s    = S^oo - S^oi (S^ii)⁻¹ S^io                    (Schur complement)
    S_c(x) = (ν' + δ²) / (ν' + Dx) · S_s = S_al + S_ep(x)
    S_al   = ν' / (ν' + Dx) · S_s,   S_ep(x) = δ² / (ν' + Dx) · S_s
    ν_c    = ν' + Dx
    w_k(x) ∝ π_k St(x | m_k^i, S_k^ii, ν'_k)

Every conditional scale is a fixed matrix ``S_s,k`` times a per-state scalar,
so the pair eigenbases of the ``S_s,k`` are computed once
(:class:`~models.covariances.PairwiseEigen`) and reused by :func:`models.renyi2`.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ._validation import as_finite_array, frozen, logsumexp
from .errors import InvalidInputError
from .covariances import PairwiseEigen, ScaledCovariances
from .mixtures import GaussianMixture, StudentTMixture, student_t_logpdf

__all__ = ["ConditionalTMixture", "TMixtureConditioner", "EPISTEMIC_JITTER", "PARTS"]

#: Floor added to the epistemic scalar ``e_k(x)`` before moment matching, so that
#: ``S_ep`` stays positive definite at ``x = m^i`` (a jitter of ``1e-9 · S_s``,
#: i.e. scaled to the data).
EPISTEMIC_JITTER = 1e-9

PARTS = ("total", "aleatoric", "epistemic")


class ConditionalTMixture:
    """``p(u | x) = Σ_k w_k(x) St(u | μ_k(x), S_c,k(x), ν_c,k)`` for one state or a batch.

    Shapes (``B`` absent for a single state): ``weights (B, K)``, ``means (B, K, Du)``,
    ``scales / aleatoric_scales / epistemic_scales (B, K, Du, Du)``, ``dofs (K,)``.
    Scale matrices are materialised lazily; :meth:`moment_matched` never needs them.
    """

    def __init__(self, weights, means, delta2, joint_dofs, n_inputs, schur, pairs: PairwiseEigen, batched: bool):
        self.weights = weights
        self.means = means
        self.mahalanobis2 = delta2
        self.joint_dofs = joint_dofs
        self.dofs = joint_dofs + n_inputs
        self.schur = schur
        self.pairs = pairs
        self.batched = batched
        for a in (weights, means, delta2):
            a.setflags(write=False)

    # -- the scalar factors of the three scales ----------------------------------
    @property
    def total_factor(self) -> np.ndarray:
        """``c_k(x) = (ν' + δ²) / (ν' + Dx)``."""
        return (self.joint_dofs + self.mahalanobis2) / self.dofs

    @property
    def aleatoric_factor(self) -> np.ndarray:
        """``a_k = ν' / (ν' + Dx)`` (broadcast to the batch)."""
        return np.broadcast_to(self.joint_dofs / self.dofs, self.mahalanobis2.shape)

    @property
    def epistemic_factor(self) -> np.ndarray:
        """``e_k(x) = δ² / (ν' + Dx)``."""
        return self.mahalanobis2 / self.dofs

    def factor(self, part: str) -> np.ndarray:
        if part not in PARTS:
            raise InvalidInputError(f"part must be one of {PARTS}, got {part!r}")
        return {"total": self.total_factor, "aleatoric": self.aleatoric_factor, "epistemic": self.epistemic_factor}[
            part
        ]

    def _scales(self, factor: np.ndarray) -> np.ndarray:
        out = factor[..., None, None] * self.schur
        out.setflags(write=False)
        return out

    @cached_property
    def scales(self) -> np.ndarray:
        """Total scales ``S_c,k(x)``."""
        return self._scales(self.total_factor)

    @cached_property
    def aleatoric_scales(self) -> np.ndarray:
        return self._scales(self.aleatoric_factor)

    @cached_property
    def epistemic_scales(self) -> np.ndarray:
        return self._scales(self.epistemic_factor)

    @property
    def n_components(self) -> int:
        return self.weights.shape[-1]

    def moment_matched(self, part: str = "total") -> GaussianMixture:
        """Gaussian mixture with the same weights and means, covariances ``ν_c/(ν_c-2) · S_part``.

        ``part`` is ``"total"``, ``"aleatoric"`` or ``"epistemic"`` (the latter
        with the scalar floored by :data:`EPISTEMIC_JITTER`). Covariances are
        kept in the structured form ``s_k · S_s,k`` (math.md §5b).
        """
        f = self.factor(part)
        if part == "epistemic":
            f = f + EPISTEMIC_JITTER
        mm = self.dofs / (self.dofs - 2.0)
        cov = ScaledCovariances(self.schur, mm * f, self.pairs)
        return GaussianMixture(self.weights, self.means, cov, validate=False)

    def as_student_t(self, b: int | None = None) -> StudentTMixture:
        """The conditional of one state as a :class:`StudentTMixture`."""
        if self.batched and b is None:
            raise InvalidInputError("a batched conditional needs the batch index b")
        sel = (b,) if self.batched else ()
        return StudentTMixture(self.weights[sel], self.means[sel], self.scales[sel], self.dofs)

    def mean(self) -> np.ndarray:
        """Mean action ``Σ_k w_k μ_k(x)`` (every ``ν_c > 1``, so the mean exists)."""
        return np.einsum("...k,...kd->...d", self.weights, self.means)

    def sample(self, rng=None) -> np.ndarray:
        """One draw per state: ``(B, Du)`` (or ``(Du,)``)."""
        rng = np.random.default_rng(rng)
        w = np.atleast_2d(self.weights)
        mu = self.means.reshape((-1,) + self.means.shape[-2:])
        c = np.atleast_2d(self.total_factor)
        n, k = w.shape
        comp = (np.cumsum(w, axis=1) > rng.random((n, 1))).argmax(axis=1)
        comp = np.minimum(comp, k - 1)
        chol = np.linalg.cholesky(self.schur)[comp]  # (n, Du, Du)
        z = rng.standard_normal((n, self.schur.shape[-1]))
        nu = self.dofs[comp]
        g = rng.chisquare(nu)
        rows = np.arange(n)
        u = mu[rows, comp] + np.sqrt(c[rows, comp] * nu / g)[:, None] * np.einsum("nij,nj->ni", chol, z)
        return u if self.batched else u[0]


class TMixtureConditioner:
    """Precomputed conditioning of a joint t-mixture on its first ``n_inputs`` coordinates.

    Args:
        joint: the predictive mixture over ``ξ = [x; u]``.
        n_inputs: ``Dx``; the remaining coordinates are the outputs.
    """

    def __init__(self, joint: StudentTMixture, n_inputs: int):
        dx = int(n_inputs)
        if not 0 < dx < joint.dim:
            raise InvalidInputError(f"n_inputs must be in 1..{joint.dim - 1}, got {n_inputs}")
        s = joint.scales
        m = joint.locations
        s_ii, s_oi, s_oo = s[:, :dx, :dx], s[:, dx:, :dx], s[:, dx:, dx:]
        chol_ii = np.linalg.cholesky(s_ii)
        self.n_inputs = dx
        self.n_outputs = joint.dim - dx
        self.log_weights = frozen(np.log(joint.weights))
        self.m_in = frozen(m[:, :dx])
        self.m_out = frozen(m[:, dx:])
        self.gain = frozen(np.linalg.solve(s_ii, np.swapaxes(s_oi, 1, 2)).swapaxes(1, 2))  # S^oi (S^ii)⁻¹
        schur = s_oo - np.einsum("koi,kpi->kop", self.gain, s_oi)
        self.schur = frozen(0.5 * (schur + np.swapaxes(schur, 1, 2)))
        self.chol_in_inv = frozen(np.linalg.inv(chol_ii))  # δ² = |L⁻¹ (x - m^i)|²
        self.logdet_in = frozen(2.0 * np.sum(np.log(np.diagonal(chol_ii, axis1=1, axis2=2)), axis=1))
        self.joint_dofs = frozen(joint.dofs)
        if np.any(self.joint_dofs + dx <= 2):
            raise InvalidInputError("conditional dofs ν' + Dx must exceed 2 for moment matching")
        self.pairs = PairwiseEigen.from_bases(self.schur)
        # [L⁻¹; S^oi (S^ii)⁻¹] stacked: one matmul per component gives whitened inputs and means.
        self._whiten_gain = frozen(np.concatenate([self.chol_in_inv, self.gain], axis=1))  # (K, Dx+Du, Dx)
        # Gate w_k(x) ∝ π_k St(x | m^i, S^ii, ν'): log π_k + log St at δ² = 0 (state-independent) ...
        self._log_gate0 = frozen(
            self.log_weights + student_t_logpdf(np.zeros(len(m)), self.logdet_in, self.joint_dofs, dx)
        )
        # ... minus ((ν' + Dx)/2) log(1 + δ²/ν').
        self._gate_power = frozen(0.5 * (self.joint_dofs + dx))

    def condition(self, x) -> ConditionalTMixture:
        """Condition on one state ``(Dx,)`` or a batch ``(N, Dx)`` (vectorised)."""
        arr = as_finite_array(x, "x")
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.n_inputs:
            raise InvalidInputError(
                f"x must have shape ({self.n_inputs},) or (N, {self.n_inputs}), got {arr.shape}"
            )
        batched = arr.ndim == 2
        X = arr if batched else arr[None]
        dx = self.n_inputs
        # Computed in a (K, ·, B) layout (states innermost: long vectorised loops), returned
        # as (B, K, ·) views; renyi2 transposes back without a copy.
        d = X.T[None, :, :] - self.m_in[:, :, None]  # (K, Dx, B)
        r = np.matmul(self._whiten_gain, d)  # (K, Dx+Du, B): L⁻¹(x - m^i) and S^oi (S^ii)⁻¹ (x - m^i)
        y = r[:, :dx]
        delta2 = np.einsum("kib,kib->kb", y, y)  # (K, B)
        means = r[:, dx:]
        means += self.m_out[:, :, None]  # (K, Du, B)
        logw = np.log1p(delta2 / self.joint_dofs[:, None])
        logw *= -self._gate_power[:, None]
        logw += self._log_gate0[:, None]  # log π_k + log St(x | m^i_k, S^ii_k, ν'_k)
        with np.errstate(over="ignore", invalid="ignore"):
            w = np.exp(logw - logsumexp(logw, axis=0, keepdims=True))
        bad = ~(np.all(np.isfinite(w), axis=0) & np.all(np.isfinite(means), axis=(0, 1)) & np.all(np.isfinite(delta2), axis=0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InvalidInputError(
                f"x = {X[i].tolist()} is so far from the data that the conditional overflows "
                f"(squared Mahalanobis distance not finite in double precision)")
        w, means, delta2 = w.T, means.transpose(2, 0, 1), delta2.T  # (B, K), (B, K, Du), (B, K)
        if not batched:
            w, means, delta2 = w[0], means[0], delta2[0]
        return ConditionalTMixture(w, means, delta2, self.joint_dofs, self.n_inputs, self.schur, self.pairs, batched)

"""Gaussian and Student-t mixtures over plain numpy arrays.

A :class:`GaussianMixture` may carry a leading batch dimension (one mixture
per state, as the conditional policy produces); density evaluation, sampling,
marginals and conditioning work on an unbatched mixture, products and
entropies on both.

Covariances of a mixture can be given explicitly or *structured* as a fixed
matrix times a per-mixture scalar, ``Σ_bk = s_bk · S_k`` (:class:`ScaledCovariances`),
which is exactly the form of every conditional covariance of a BGMM policy
(math.md §5b) and lets :func:`models.entropy.renyi2` avoid a Cholesky per pair.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

from ._validation import as_finite_array, logsumexp
from .covariances import ScaledCovariances
from .errors import InvalidInputError

__all__ = [
    "GaussianMixture",
    "StudentTMixture",
    "gaussian_logpdf",
    "student_t_logpdf",
]

LOG_2PI = float(np.log(2.0 * np.pi))


def _cholesky(cov: np.ndarray, name: str) -> np.ndarray:
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as exc:
        raise InvalidInputError(f"{name} must be symmetric positive definite") from exc


def _maha_logdet(diff: np.ndarray, chol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances ``dᵀΣ⁻¹d`` and ``log|Σ|`` from a Cholesky factor.

    Args:
        diff: ``(..., N, D)`` differences.
        chol: ``(..., D, D)`` lower Cholesky factor of ``Σ`` (broadcast over ``N``).
    """
    # Solve L y = d for every row: y = L^-1 d.
    linv = np.linalg.inv(chol)
    y = np.einsum("...ij,...nj->...ni", linv, diff)
    maha = np.einsum("...ni,...ni->...n", y, y)
    return maha, _logdet(chol)


def _logdet(chol: np.ndarray) -> np.ndarray:
    """``log|Σ| = 2 Σ_i log L_ii`` from the lower Cholesky factor ``(..., D, D)``."""
    return 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)


def gaussian_logpdf(maha: np.ndarray, logdet: np.ndarray, dim: int) -> np.ndarray:
    """``log N`` from the squared Mahalanobis distance and log-determinant.

    ``log N(x|μ,Σ) = -½ (D log 2π + log|Σ| + (x-μ)ᵀΣ⁻¹(x-μ))``.
    """
    return -0.5 * (dim * LOG_2PI + logdet + maha)


def student_t_logpdf(maha: np.ndarray, logdet: np.ndarray, dof: np.ndarray, dim: int) -> np.ndarray:
    """``log St(x | m, S, ν)`` from ``δ² = (x-m)ᵀS⁻¹(x-m)`` and ``log|S|``.

    ``log St = logΓ((ν+D)/2) - logΓ(ν/2) - (D/2) log(νπ) - ½ log|S| - ((ν+D)/2) log(1 + δ²/ν)``.
    """
    return (
        gammaln(0.5 * (dof + dim))
        - gammaln(0.5 * dof)
        - 0.5 * dim * np.log(dof * np.pi)
        - 0.5 * logdet
        - 0.5 * (dof + dim) * np.log1p(maha / dof)
    )


class GaussianMixture:
    """``p(x) = Σ_k w_k N(x | μ_k, Σ_k)``, optionally one mixture per batch element.

    Args:
        weights: ``(K,)`` or ``(B, K)`` non-negative, summing to one (renormalised
            if within 1e-6).
        means: ``(K, D)`` or ``(B, K, D)``.
        covariances: ``(K, D, D)`` or ``(B, K, D, D)`` SPD matrices, or a
            :class:`ScaledCovariances` (materialised only when needed).
    """

    __slots__ = ("_weights", "_means", "_cov", "_structure")

    def __init__(self, weights, means, covariances, *, validate: bool = True):
        if isinstance(covariances, ScaledCovariances):
            structure, cov = covariances, None
        else:
            structure, cov = None, np.asarray(covariances, dtype=float)
        w = np.asarray(weights, dtype=float)
        m = np.asarray(means, dtype=float)
        if validate:
            # Copies: the mixture freezes its arrays and must not freeze (or alias) the caller's.
            w = as_finite_array(w, "weights").copy()
            m = as_finite_array(m, "means").copy()
            if w.ndim not in (1, 2):
                raise InvalidInputError(f"weights must be (K,) or (B, K), got shape {w.shape}")
            if m.shape[:-1] != w.shape:
                raise InvalidInputError(
                    f"means must have shape {w.shape + ('D',)}, got {m.shape}"
                )
            if np.any(w < 0):
                raise InvalidInputError("weights must be non-negative")
            total = w.sum(axis=-1, keepdims=True)
            if np.any(np.abs(total - 1.0) > 1e-6):
                raise InvalidInputError(f"weights must sum to 1, got {np.ravel(total)[:3]}")
            w = w / total
            if cov is not None:
                cov = as_finite_array(cov, "covariances").copy()
                d = m.shape[-1]
                if cov.shape != m.shape + (d,):
                    raise InvalidInputError(
                        f"covariances must have shape {m.shape + (d,)}, got {cov.shape}"
                    )
                if not np.allclose(cov, np.swapaxes(cov, -1, -2), rtol=1e-8, atol=1e-12):
                    raise InvalidInputError("covariances must be symmetric")
                _cholesky(cov, "covariances")
        for a in (w, m) + ((cov,) if cov is not None else ()):
            a.setflags(write=False)
        self._weights, self._means, self._cov, self._structure = w, m, cov, structure

    # -- shape -----------------------------------------------------------------
    @property
    def weights(self) -> np.ndarray:
        return self._weights

    @property
    def means(self) -> np.ndarray:
        return self._means

    @property
    def covariances(self) -> np.ndarray:
        if self._cov is None:  # materialise s_k · S_k once, on first use
            cov = self._structure.materialise()
            cov.setflags(write=False)
            self._cov = cov
        return self._cov

    @property
    def structure(self) -> ScaledCovariances | None:
        """The ``s_k · S_k`` form of the covariances, when the mixture was built with it."""
        return self._structure

    @property
    def n_components(self) -> int:
        return self._weights.shape[-1]

    @property
    def dim(self) -> int:
        return self._means.shape[-1]

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self._weights.shape[:-1]

    def __len__(self) -> int:
        if not self.batch_shape:
            raise TypeError("an unbatched GaussianMixture has no len()")
        return self.batch_shape[0]

    def __getitem__(self, b) -> "GaussianMixture":
        """The mixture of batch element ``b``."""
        if not self.batch_shape:
            raise TypeError("an unbatched GaussianMixture cannot be indexed")
        if self._cov is None and self._structure is not None:
            s = self._structure
            cov = ScaledCovariances(s.bases, s.scales[b], s.pairs)
        else:
            cov = self._cov[b]
        return GaussianMixture(self._weights[b], self._means[b], cov, validate=False)

    def _require_unbatched(self, what: str) -> None:
        if self.batch_shape:
            raise InvalidInputError(f"{what} needs an unbatched mixture; index the batch first")

    def __repr__(self) -> str:
        return f"GaussianMixture(n_components={self.n_components}, dim={self.dim}, batch_shape={self.batch_shape})"

    # -- densities -------------------------------------------------------------
    def mean(self) -> np.ndarray:
        """Mixture mean ``Σ_k w_k μ_k`` (``(D,)`` or ``(B, D)``)."""
        return np.einsum("...k,...kd->...d", self._weights, self._means)

    def component_logpdf(self, X) -> np.ndarray:
        """``log N(x_n | μ_k, Σ_k)`` for every point and component: ``(N, K)``."""
        self._require_unbatched("component_logpdf")
        X = as_finite_array(X, "X", ndim=2)
        if X.shape[1] != self.dim:
            raise InvalidInputError(f"X must have {self.dim} columns, got {X.shape[1]}")
        chol = _cholesky(self.covariances, "covariances")
        diff = X[None, :, :] - self._means[:, None, :]
        maha, logdet = _maha_logdet(diff, chol)
        return gaussian_logpdf(maha, logdet[:, None], self.dim).T

    def logpdf(self, X) -> np.ndarray:
        """``log p(x_n)`` for ``X`` of shape ``(N, D)``."""
        with np.errstate(divide="ignore"):
            logw = np.log(self._weights)
        return logsumexp(self.component_logpdf(X) + logw[None, :], axis=1)

    def sample(self, n: int, rng=None) -> np.ndarray:
        """``n`` draws, ``(n, D)``."""
        self._require_unbatched("sample")
        rng = np.random.default_rng(rng)
        counts = rng.multinomial(n, self._weights)
        chol = _cholesky(self.covariances, "covariances")
        out = []
        for k, c in enumerate(counts):
            if c:
                out.append(self._means[k] + rng.standard_normal((c, self.dim)) @ chol[k].T)
        x = np.concatenate(out, axis=0) if out else np.empty((0, self.dim))
        return x[rng.permutation(n)]

    # -- algebra ---------------------------------------------------------------
    def marginal(self, indices) -> "GaussianMixture":
        """Marginal over the coordinates ``indices`` (same weights, sub-blocks)."""
        idx = np.asarray(indices, dtype=int)
        cov = self.covariances
        return GaussianMixture(
            self._weights,
            self._means[..., idx],
            cov[..., idx[:, None], idx[None, :]],
            validate=False,
        )

    def condition(self, indices, values) -> "GaussianMixture":
        """Gaussian conditioning on ``x[indices] = values`` (Gaussian mixture regression).

        For each component, with input block ``i`` and output block ``o``::

            μ_o|i = μ_o + Σ_oi Σ_ii⁻¹ (x_i - μ_i),   Σ_o|i = Σ_oo - Σ_oi Σ_ii⁻¹ Σ_io
            w_k(x_i) ∝ w_k N(x_i | μ_i,k, Σ_ii,k)
        """
        self._require_unbatched("condition")
        idx = np.asarray(indices, dtype=int)
        val = as_finite_array(values, "values", ndim=1)
        if val.shape != idx.shape:
            raise InvalidInputError(f"values must have shape {idx.shape}, got {val.shape}")
        out = np.setdiff1d(np.arange(self.dim), idx)
        cov = self.covariances
        s_ii = cov[:, idx[:, None], idx[None, :]]
        s_oi = cov[:, out[:, None], idx[None, :]]
        s_oo = cov[:, out[:, None], out[None, :]]
        gain = np.linalg.solve(s_ii, np.swapaxes(s_oi, 1, 2)).swapaxes(1, 2)  # Σ_oi Σ_ii⁻¹
        diff = val[None, :] - self._means[:, idx]
        means = self._means[:, out] + np.einsum("kod,kd->ko", gain, diff)
        covs = s_oo - np.einsum("kod,kpd->kop", gain, s_oi)
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
        chol = _cholesky(s_ii, "input covariances")
        maha, logdet = _maha_logdet(diff[:, None, :], chol)
        with np.errstate(divide="ignore"):
            logw = np.log(self._weights) + gaussian_logpdf(maha[:, 0], logdet, len(idx))
        w = np.exp(logw - logsumexp(logw))
        return GaussianMixture(w, means, covs, validate=False)

    def product(self, mean, covariance) -> "GaussianMixture":
        """Product with a Gaussian ``N(μ_s, Σ_s)``, renormalised (math.md §8).

        ``Σ'_k = (Σ_k⁻¹ + Σ_s⁻¹)⁻¹``, ``μ'_k = Σ'_k (Σ_k⁻¹ μ_k + Σ_s⁻¹ μ_s)``,
        ``w'_k ∝ w_k N(μ_k | μ_s, Σ_k + Σ_s)``. ``mean`` may be batched
        (``(B, D)``) to match a batched mixture.
        """
        mu_s = as_finite_array(mean, "mean")
        sig_s = as_finite_array(covariance, "covariance")
        d = self.dim
        if mu_s.shape[-1] != d or sig_s.shape[-2:] != (d, d):
            raise InvalidInputError(
                f"the Gaussian expert must have dimension {d}, got mean {mu_s.shape} and covariance {sig_s.shape}"
            )
        cov = self.covariances
        # Work with Σ_k + Σ_s once: Σ' = Σ_k (Σ_k + Σ_s)⁻¹ Σ_s, μ' = μ_k + Σ_k (Σ_k + Σ_s)⁻¹ (μ_s - μ_k).
        # One solve with (Σ_k + Σ_s) for both right-hand sides [μ_s - μ_k, Σ_s]; the Mahalanobis
        # term of the weights is (μ_s - μ_k)ᵀ (Σ_k + Σ_s)⁻¹ (μ_s - μ_k) from the same solve, the
        # log-determinant from the Cholesky factor (which also checks positive definiteness).
        tot = cov + sig_s[..., None, :, :]
        chol = _cholesky(tot, "Σ_k + Σ_s")
        diff = mu_s[..., None, :] - self._means
        batch = np.broadcast_shapes(tot.shape[:-2], diff.shape[:-1])
        rhs = np.concatenate([np.broadcast_to(diff[..., None], batch + (d, 1)),
                              np.broadcast_to(sig_s[..., None, :, :], batch + (d, d))], axis=-1)
        sol = np.linalg.solve(np.broadcast_to(tot, batch + (d, d)), rhs)
        sol_diff, sol_s = sol[..., 0], sol[..., 1:]
        means = self._means + np.einsum("...kij,...kj->...ki", cov, sol_diff)
        covs = cov @ sol_s
        covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
        # A batched expert on an unbatched mixture: give every batch element its covariances.
        covs = np.broadcast_to(covs, means.shape + (d,))
        maha = np.einsum("...ki,...ki->...k", diff, sol_diff)
        with np.errstate(divide="ignore"):
            logw = np.log(self._weights) + gaussian_logpdf(maha, _logdet(chol), d)
        w = np.exp(logw - logsumexp(logw, axis=-1, keepdims=True))
        return GaussianMixture(w, means, covs, validate=False)


class StudentTMixture:
    """``p(x) = Σ_k π_k St(x | m_k, S_k, ν_k)`` with scale matrices ``S_k``.

    Each component's covariance is ``ν_k/(ν_k-2) · S_k`` (for ``ν_k > 2``).

    Args:
        weights: ``(K,)``; locations: ``(K, D)``; scales: ``(K, D, D)`` SPD;
        dofs: ``(K,)`` positive degrees of freedom.
    """

    __slots__ = ("_weights", "_locations", "_scales", "_dofs", "_chol")

    def __init__(self, weights, locations, scales, dofs):
        # Copies: the mixture freezes its arrays and must not freeze (or alias) the caller's.
        w = as_finite_array(weights, "weights", ndim=1).copy()
        m = as_finite_array(locations, "locations", ndim=2).copy()
        s = as_finite_array(scales, "scales", ndim=3).copy()
        v = as_finite_array(dofs, "dofs", ndim=1).copy()
        k, d = m.shape
        if w.shape != (k,) or v.shape != (k,) or s.shape != (k, d, d):
            raise InvalidInputError(
                f"inconsistent shapes: weights {w.shape}, locations {m.shape}, scales {s.shape}, dofs {v.shape}"
            )
        if np.any(w < 0) or abs(w.sum() - 1.0) > 1e-6:
            raise InvalidInputError("weights must be non-negative and sum to 1")
        if np.any(v <= 0):
            raise InvalidInputError("dofs must be positive")
        self._chol = _cholesky(s, "scales")
        w = w / w.sum()
        for a in (w, m, s, v, self._chol):
            a.setflags(write=False)
        self._weights, self._locations, self._scales, self._dofs = w, m, s, v

    weights = property(lambda self: self._weights)
    locations = property(lambda self: self._locations)
    scales = property(lambda self: self._scales)
    dofs = property(lambda self: self._dofs)
    n_components = property(lambda self: self._weights.shape[0])
    dim = property(lambda self: self._locations.shape[1])

    def __repr__(self) -> str:
        return f"StudentTMixture(n_components={self.n_components}, dim={self.dim})"

    def component_logpdf(self, X) -> np.ndarray:
        """``log St(x_n | m_k, S_k, ν_k)``: ``(N, K)``."""
        X = as_finite_array(X, "X", ndim=2)
        if X.shape[1] != self.dim:
            raise InvalidInputError(f"X must have {self.dim} columns, got {X.shape[1]}")
        diff = X[None, :, :] - self._locations[:, None, :]
        maha, logdet = _maha_logdet(diff, self._chol)
        return student_t_logpdf(maha, logdet[:, None], self._dofs[:, None], self.dim).T

    def logpdf(self, X) -> np.ndarray:
        with np.errstate(divide="ignore"):
            logw = np.log(self._weights)
        return logsumexp(self.component_logpdf(X) + logw[None, :], axis=1)

    def sample(self, n: int, rng=None) -> np.ndarray:
        """``n`` draws via ``m + L z / sqrt(g/ν)``, ``z ~ N(0, I)``, ``g ~ χ²_ν``."""
        rng = np.random.default_rng(rng)
        comp = rng.choice(self.n_components, size=n, p=self._weights)
        z = rng.standard_normal((n, self.dim))
        g = rng.chisquare(self._dofs[comp])
        x = np.einsum("nij,nj->ni", self._chol[comp], z) / np.sqrt(g / self._dofs[comp])[:, None]
        return self._locations[comp] + x

    def marginal(self, indices) -> "StudentTMixture":
        """Marginal over ``indices``: a t keeps its dof, its scale is the sub-block."""
        idx = np.asarray(indices, dtype=int)
        return StudentTMixture(
            self._weights, self._locations[:, idx], self._scales[:, idx[:, None], idx[None, :]], self._dofs
        )

    def moment_matched(self) -> GaussianMixture:
        """Same weights and means, covariances ``ν/(ν-2) · S`` (requires ``ν > 2``)."""
        if np.any(self._dofs <= 2):
            raise InvalidInputError("moment matching needs every dof > 2")
        f = self._dofs / (self._dofs - 2.0)
        return GaussianMixture(self._weights, self._locations, f[:, None, None] * self._scales, validate=False)

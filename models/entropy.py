"""Closed-form quadratic Rényi entropy of Gaussian mixtures (math.md §5, §5b)."""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from .errors import InvalidInputError
from .mixtures import LOG_2PI, GaussianMixture, _cholesky, _maha_logdet, gaussian_logpdf

__all__ = ["renyi2", "renyi2_pairwise"]


def _pair_log_terms_dense(w: np.ndarray, mu: np.ndarray, cov: np.ndarray, ii, jj) -> np.ndarray:
    """``log N(μ_i | μ_j, Σ_i + Σ_j)`` for every pair, one Cholesky per pair (batched)."""
    d = mu.shape[-1]
    diff = mu[..., ii, :] - mu[..., jj, :]
    chol = _cholesky(cov[..., ii, :, :] + cov[..., jj, :, :], "Σ_i + Σ_j")
    maha, logdet = _maha_logdet(diff[..., None, :], chol)
    return gaussian_logpdf(maha[..., 0], logdet, d)


def _pair_log_terms_structured(mu: np.ndarray, structure) -> np.ndarray:
    """Same terms with ``Σ_k = s_k S_k`` and precomputed pair eigenbases (math.md §5b).

    ``log det(s_i S_i + s_j S_j) = log det S_i + Σ_l log(s_i + s_j λ_l)`` and
    ``dᵀ(s_i S_i + s_j S_j)⁻¹d = Σ_l (Vᵀd)_l² / (s_i + s_j λ_l)``.
    """
    pe = structure.pairs
    d = mu.shape[-1]
    diff = mu[..., pe.i, :] - mu[..., pe.j, :]  # (..., P, D)
    proj = np.einsum("pdl,...pd->...pl", pe.eigvecs, diff)  # Vᵀ d
    s = structure.scales
    denom = s[..., pe.i, None] + s[..., pe.j, None] * pe.eigvals  # (..., P, D)
    maha = np.sum(proj * proj / denom, axis=-1)
    logdet = pe.logdet_i + np.sum(np.log(denom), axis=-1)
    return -0.5 * (d * LOG_2PI + logdet + maha)


def renyi2_pairwise(gmm: GaussianMixture) -> np.ndarray:
    """Reference implementation: a Cholesky of ``Σ_i + Σ_j`` for every ordered pair.

    Kept as the straightforward baseline for tests and benchmarks; see :func:`renyi2`.
    """
    w, mu, cov = gmm.weights, gmm.means, gmm.covariances
    k = gmm.n_components
    ii, jj = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    terms = logw[..., ii] + logw[..., jj] + _pair_log_terms_dense(w, mu, cov, ii, jj)
    return -logsumexp(terms, axis=-1)


def renyi2(gmm: GaussianMixture) -> np.ndarray | float:
    """Quadratic Rényi entropy ``H2(p) = -log ∫ p(u)² du`` of a Gaussian mixture.

    For ``p = Σ_k w_k N(μ_k, Σ_k)``::

        H2(p) = -log Σ_i Σ_j w_i w_j N(μ_i | μ_j, Σ_i + Σ_j)

    evaluated over the ``K(K+1)/2`` distinct pairs (off-diagonal ones counted
    twice) with log-sum-exp. Batched mixtures give one entropy per batch
    element. When the covariances are structured as ``s_k · S_k`` with
    precomputed pair eigenbases (as for a conditional BGMM policy) no
    Cholesky is taken per state (math.md §5b).

    Returns:
        A float for an unbatched mixture, else an array of ``batch_shape``.
    """
    if not isinstance(gmm, GaussianMixture):
        raise InvalidInputError(f"renyi2 needs a GaussianMixture, got {type(gmm).__name__}")
    w, mu = gmm.weights, gmm.means
    structure = gmm.structure
    if structure is not None and structure.pairs is not None:
        pe = structure.pairs
        ii, jj = pe.i, pe.j
        log_terms = _pair_log_terms_structured(mu, structure)
    else:
        ii, jj = np.triu_indices(gmm.n_components)
        log_terms = _pair_log_terms_dense(w, mu, gmm.covariances, ii, jj)
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    multiplicity = np.where(ii == jj, 0.0, np.log(2.0))
    h = -logsumexp(logw[..., ii] + logw[..., jj] + multiplicity + log_terms, axis=-1)
    return float(h) if np.ndim(h) == 0 else h

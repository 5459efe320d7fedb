"""Closed-form quadratic Rényi entropy of Gaussian mixtures (math.md §5, §5b)."""

from __future__ import annotations

import numpy as np

from ._validation import logsumexp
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


#: States per block in :func:`_pair_log_terms_structured`: keeps its ``(P, D, block)``
#: temporaries small enough to stay in cache for a Panda-sized policy (K = 20, D = 7).
_STATE_BLOCK = 64


def _pair_log_terms_structured(mu: np.ndarray, structure) -> np.ndarray:
    """Same terms with ``Σ_k = s_k S_k`` and precomputed pair eigenbases (math.md §5b).

    ``log det(s_i S_i + s_j S_j) = log det S_i + Σ_l log(s_i + s_j λ_l)`` and
    ``dᵀ(s_i S_i + s_j S_j)⁻¹d = Σ_l (Vᵀd)_l² / (s_i + s_j λ_l)``.

    Evaluated with the states innermost (``(P, D, B)`` blocks) and the sum of logs taken as
    the log of the product (one log per pair instead of ``D``), falling back to the sum of
    logs wherever the product leaves the normal floating-point range.
    """
    pe = structure.pairs
    k, d = mu.shape[-2:]
    batch = mu.shape[:-2]
    n = int(np.prod(batch, dtype=int))
    # (K, D, n) and (K, n); for a conditional's mixture these are copy-free (it is stored that way).
    mk = np.ascontiguousarray(np.moveaxis(mu.reshape((n, k, d)), 0, -1))
    sk = np.ascontiguousarray(np.broadcast_to(structure.scales, batch + (k,)).reshape((n, k)).T)
    vt, lam = pe.eigvecs_t, pe.eigvals[:, :, None]
    n_pairs = len(pe.i)
    maha = np.empty((n_pairs, n))
    prod = np.empty((n_pairs, n))
    block = max(1, min(_STATE_BLOCK, n))
    proj = np.empty((n_pairs, d, block))
    den = np.empty((n_pairs, d, block))
    with np.errstate(over="ignore", under="ignore"):
        for a in range(0, n, block):
            b = min(a + block, n)
            pj, dn = proj[..., : b - a], den[..., : b - a]
            np.matmul(vt, mk[pe.i, :, a:b] - mk[pe.j, :, a:b], out=pj)  # Vᵀ (μ_i - μ_j)
            np.multiply(lam, sk[pe.j, None, a:b], out=dn)
            dn += sk[pe.i, None, a:b]  # s_i + s_j λ_l
            np.square(pj, out=pj)
            pj /= dn
            np.sum(pj, axis=1, out=maha[:, a:b])
            np.prod(dn, axis=1, out=prod[:, a:b])
    tiny, huge = np.finfo(float).tiny, np.finfo(float).max
    bad = ~((prod > tiny) & (prod < huge))
    logdet = np.log(np.where(bad, 1.0, prod))
    if bad.any():  # extreme scales: Σ_l log(s_i + s_j λ_l) directly
        p_idx, s_idx = np.nonzero(bad)
        den_bad = sk[pe.i[p_idx], s_idx][:, None] + sk[pe.j[p_idx], s_idx][:, None] * pe.eigvals[p_idx]
        logdet[bad] = np.sum(np.log(den_bad), axis=1)
    out = maha + logdet
    out += (pe.logdet_i + d * LOG_2PI)[:, None]
    out *= -0.5
    return out.T.reshape(batch + (n_pairs,))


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

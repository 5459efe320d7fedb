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


#: States per block in :func:`_renyi2_structured`: keeps its ``(P, D, block)``
#: temporaries in cache for a Panda-sized policy (K = 20, D = 7).
_STATE_BLOCK = 96
_TINY, _HUGE = np.finfo(float).tiny, np.finfo(float).max
#: Pairs whose Cauchy–Schwarz bound is this far (in log) below the largest term are skipped.
_NEGLIGIBLE = 50.0


def _renyi2_structured(w: np.ndarray, mu: np.ndarray, structure) -> np.ndarray:
    """H2 with ``Σ_k = s_k S_k`` and precomputed pair eigenbases (math.md §5b); shape ``batch``.

    For a pair ``i < j``::

        log det(s_i S_i + s_j S_j) = log det S_i + Σ_l log(s_i + s_j λ_l)
        dᵀ(s_i S_i + s_j S_j)⁻¹d  = Σ_l (Vᵀd)_l² / (s_i + s_j λ_l)

    and for ``i = j`` (``d = 0``) ``log det(2 s_i S_i) = log det S_i + D log(2 s_i)``.

    Evaluated block by block with the states innermost (``(P, D, block)`` arrays: long
    vectorised loops that stay in cache). The log-sum-exp is shifted by the largest
    diagonal term: by Cauchy–Schwarz (``∫p_i p_j ≤ (∫p_i² ∫p_j²)^½``) a cross term is at
    most ``log 2 + ½(diag_i + diag_j)``, so nothing overflows, the sum is at least 1, and
    pairs whose bound is ``e^-50`` below the largest term in every state of a block are
    skipped (they cannot change the double-precision sum; neighbouring states, as in a
    grid or a path, skip many). ``exp(-½ Σ_l log(s_i + s_j λ_l))`` is taken as
    ``1/sqrt(Π_l (s_i + s_j λ_l))`` unless a product leaves the normal range.
    """
    pe = structure.pairs
    k, d = mu.shape[-2:]
    batch = mu.shape[:-2]
    n = int(np.prod(batch, dtype=int))
    # (K, D, n), (K, n), (K, n): copy-free for a conditional's mixture (it is stored that way).
    mk = np.ascontiguousarray(mu.reshape((n, k, d)).transpose(1, 2, 0))
    scales = structure.scales
    if scales.shape != batch + (k,):
        scales = np.broadcast_to(scales, batch + (k,))
    sk = np.ascontiguousarray(scales.reshape((n, k)).T)
    with np.errstate(divide="ignore"):
        logw = np.log(w.reshape((n, k)).T)
    io, jo, vt, lam, logdet_off = pe.off_diagonal
    const_off = d * LOG_2PI + logdet_off - 2.0 * np.log(2.0)  # -½(... - 2 log 2) = ... + log 2
    const_diag = -0.5 * (d * LOG_2PI + d * np.log(2.0) + pe.logdet_bases)
    n_off = len(io)
    block = max(1, min(_STATE_BLOCK, n))
    # Block buffers, allocated once per call.
    proj = np.empty((n_off, d, block))
    den = np.empty((n_off, d, block))
    off = np.empty((n_off, block))
    h = np.empty(n)
    cut = -(_NEGLIGIBLE + np.log(2.0))
    with np.errstate(over="ignore", under="ignore", divide="ignore"):
        for a in range(0, n, block):
            b = min(a + block, n)
            w_ = b - a
            lw, s = logw[:, a:b], sk[:, a:b]
            # Pairs (k, k): log w_k² N(μ_k | μ_k, 2 s_k S_k); their maximum is the shift.
            diag = -0.5 * d * np.log(s) + 2.0 * lw + const_diag[:, None]  # (K, block)
            shift = diag.max(axis=0)
            diag -= shift
            total = np.add.reduce(np.exp(diag), axis=0)
            # Cauchy–Schwarz: the term of a pair i < j is at most log 2 + ½(diag_i + diag_j).
            # Pairs more than e^-50 below the largest term in every state of the block cannot
            # change the sum in double precision: skip them.
            peak = diag.max(axis=1)
            live = np.flatnonzero(peak[io] + peak[jo] >= 2.0 * cut)
            m = len(live)
            if m:
                if m < n_off:
                    pi, pj_, pv, pl, pc = io[live], jo[live], vt[live], lam[live], const_off[live]
                else:
                    pi, pj_, pv, pl, pc = io, jo, vt, lam, const_off
                pj, dn, t = proj[:m, :, :w_], den[:m, :, :w_], off[:m, :w_]
                mb = np.ascontiguousarray(mk[:, :, a:b])  # gathers from a contiguous block are memcpys
                df = mb[pi]
                df -= mb[pj_]
                np.matmul(pv, df, out=pj)  # Vᵀ (μ_i - μ_j)
                np.multiply(pl, s[pj_][:, None, :], out=dn)
                dn += s[pi][:, None, :]  # s_i + s_j λ_l
                np.square(pj, out=pj)
                pj /= dn
                # Without the determinant: -½(Mahalanobis + const) + log w_i + log w_j - shift.
                e = np.add.reduce(pj, axis=1)
                e += pc[:, None]
                e *= -0.5
                e += lw[pi]
                e += lw[pj_]
                e -= shift
                np.multiply.reduce(dn, axis=1, out=t)  # Π_l (s_i + s_j λ_l)
                if t.min() > _TINY and t.max() < _HUGE:
                    np.exp(e, out=e)  # e ≤ log 2 + ½ log Π ≤ 355: no overflow
                    np.sqrt(t, out=t)
                    e /= t  # exp(e - ½ log Π) without a log per pair
                else:
                    e -= 0.5 * np.add.reduce(np.log(dn), axis=1)
                    np.exp(e, out=e)
                total += np.add.reduce(e, axis=0)
            h[a:b] = -(shift + np.log(total))
    return h.reshape(batch)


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
        h = _renyi2_structured(w, mu, structure)
        return float(h) if np.ndim(h) == 0 else h
    ii, jj = np.triu_indices(gmm.n_components)
    log_terms = _pair_log_terms_dense(w, mu, gmm.covariances, ii, jj)
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    multiplicity = np.where(ii == jj, 0.0, np.log(2.0))
    h = -logsumexp(logw[..., ii] + logw[..., jj] + multiplicity + log_terms, axis=-1)
    return float(h) if np.ndim(h) == 0 else h

"""Structured covariances ``Σ_bk = s_bk · S_k`` and the pairwise eigen-decompositions that make their
Rényi entropy cheap (math.md §5b)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._validation import frozen

__all__ = ["PairwiseEigen", "ScaledCovariances"]


@dataclass(frozen=True, eq=False)
class PairwiseEigen:
    """Generalised eigen-decompositions of every pair of fixed matrices (math.md §5b).

    For each pair ``(i, j)`` with ``i <= j``: ``S_j v = λ S_i v`` with
    ``Vᵀ S_i V = I``, so that for any scalars ``a, b > 0``::

        log det(a S_i + b S_j) = log det S_i + Σ_l log(a + b λ_l)
        dᵀ (a S_i + b S_j)⁻¹ d  = Σ_l (Vᵀd)_l² / (a + b λ_l)

    Attributes:
        i, j: ``(P,)`` component indices of the ``P = K(K+1)/2`` pairs.
        logdet_i: ``(P,)`` ``log det S_i``.
        eigvals: ``(P, D)`` the ``λ_l``.
        eigvecs: ``(P, D, D)`` the ``V`` (columns are eigenvectors).
    """

    i: np.ndarray
    j: np.ndarray
    logdet_i: np.ndarray
    eigvals: np.ndarray
    eigvecs: np.ndarray

    @classmethod
    def from_bases(cls, bases: np.ndarray) -> "PairwiseEigen":
        from scipy.linalg import eigh

        bases = np.asarray(bases, dtype=float)
        k = bases.shape[0]
        ii, jj = np.triu_indices(k)
        logdets = np.array([np.linalg.slogdet(b)[1] for b in bases])
        vals = np.empty((len(ii), bases.shape[1]))
        vecs = np.empty((len(ii), bases.shape[1], bases.shape[1]))
        for p, (a, b) in enumerate(zip(ii, jj)):
            vals[p], vecs[p] = eigh(bases[b], bases[a])
        return cls(frozen(ii).astype(int), frozen(jj).astype(int), frozen(logdets[ii]), frozen(vals), frozen(vecs))

    @cached_property
    def off_diagonal(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pairs ``i < j`` laid out for a batched evaluation (cached).

        Returns:
            ``(i, j, Vᵀ, λ, logdet_i)`` of those pairs, with ``Vᵀ`` ``(P', D, D)``
            contiguous and ``λ`` ``(P', D, 1)``.
        """
        off = self.i != self.j
        i, j = self.i[off], self.j[off]
        i.setflags(write=False)
        j.setflags(write=False)
        vt = frozen(np.swapaxes(self.eigvecs[off], 1, 2))
        return i, j, vt, frozen(self.eigvals[off][:, :, None]), frozen(self.logdet_i[off])

    @cached_property
    def logdet_bases(self) -> np.ndarray:
        """``(K,)`` ``log det S_k`` (from the pairs ``(k, k)``; cached)."""
        diag = self.i == self.j
        out = np.empty(int(self.i.max()) + 1)
        out[self.i[diag]] = self.logdet_i[diag]
        return frozen(out)


@dataclass(frozen=True, eq=False)
class ScaledCovariances:
    """Covariances of the form ``Σ_bk = s_bk · S_k`` (a fixed matrix times a scalar).

    Attributes:
        bases: ``(K, D, D)`` the fixed SPD matrices ``S_k``.
        scales: ``(..., K)`` the positive scalars ``s_k`` (leading batch allowed).
        pairs: optional precomputed :class:`PairwiseEigen` of ``bases``.
    """

    bases: np.ndarray
    scales: np.ndarray
    pairs: PairwiseEigen | None = None

    def materialise(self) -> np.ndarray:
        return self.scales[..., None, None] * self.bases

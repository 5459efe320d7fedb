"""The decision vector of the q fit: where each block lives, and the box it is kept in."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from models.errors import InvalidInputError
from models.mixtures import GaussianMixture

__all__ = ["LOGIT_RANGE", "LOG_2PI", "Layout"]

LOG_2PI = math.log(2.0 * math.pi)
#: Logits are kept within this distance of the (fixed) reference logit:
#: a weight ratio of e^-30 ≈ 1e-13 is dead for every practical purpose.
LOGIT_RANGE = 30.0


@dataclass(frozen=True)
class Layout:
    """Where each block of the decision vector lives.

    ``w = [means (K·D, component-major) | chol (K·T) | logits (K)]`` with
    ``T = D(D+1)/2`` per component: the D log-diagonal entries, then the strict
    lower triangle row by row (``(1,0), (2,0), (2,1), ...``).
    """

    dim: int
    k: int
    tri: int = field(init=False)
    n_w: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tri", self.dim * (self.dim + 1) // 2)
        object.__setattr__(self, "n_w", self.k * (self.dim + self.tri + 1))

    @property
    def means(self) -> slice:
        return slice(0, self.k * self.dim)

    @property
    def chol(self) -> slice:
        start = self.k * self.dim
        return slice(start, start + self.k * self.tri)

    @property
    def logits(self) -> slice:
        return slice(self.n_w - self.k, self.n_w)

    def pack(self, q: GaussianMixture) -> np.ndarray:
        """Decision vector of a mixture (Cholesky factors, log-weights as logits)."""
        d, k = self.dim, self.k
        w = np.empty(self.n_w)
        w[self.means] = np.asarray(q.means, dtype=float).reshape(k * d)
        rows, cols = np.tril_indices(d, -1)
        chol = np.empty((k, self.tri))
        for m in range(k):
            cov = np.asarray(q.covariances[m], dtype=float)
            try:
                lm = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError as exc:
                raise InvalidInputError(
                    f"init covariance {m} is not positive definite"
                ) from exc
            chol[m, :d] = np.log(np.diag(lm))
            chol[m, d:] = lm[rows, cols]
        w[self.chol] = chol.reshape(-1)
        with np.errstate(divide="ignore"):
            logits = np.log(np.asarray(q.weights, dtype=float))
        logits -= logits.max()
        w[self.logits] = np.maximum(logits, -LOGIT_RANGE)
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(weights (K,), means (K, D), chol factors (K, D, D))``."""
        d, k = self.dim, self.k
        means = np.asarray(w[self.means]).reshape(k, d)
        chol = np.asarray(w[self.chol]).reshape(k, self.tri)
        rows, cols = np.tril_indices(d, -1)
        factors = np.zeros((k, d, d))
        for m in range(k):
            factors[m][np.diag_indices(d)] = np.exp(chol[m, :d])
            factors[m][rows, cols] = chol[m, d:]
        logits = np.asarray(w[self.logits])
        weights = np.exp(logits - logits.max())
        return weights / weights.sum(), means, factors

    def mixture(self, w: np.ndarray) -> GaussianMixture:
        weights, means, factors = self.unpack(w)
        covariances = np.einsum("kij,klj->kil", factors, factors)
        return GaussianMixture(weights=weights, means=means, covariances=covariances)

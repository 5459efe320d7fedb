"""The fixed draws of the q fit (standard normal, standardised per component) and its spread-out start."""

from __future__ import annotations

import numpy as np

from models.mixtures import GaussianMixture

__all__ = ["box_spread_mixture", "moment_matched_draws"]


def moment_matched_draws(rng: np.random.Generator, k: int, d: int, n: int) -> np.ndarray:
    """Standard-normal draws ``(K, D, N)``, standardised per component.

    For each component the N draws are centred and whitened (symmetric
    inverse square root) so that ``(1/N) Σ_n ε_n = 0`` and
    ``(1/N) Σ_n ε_n ε_nᵀ = I`` exactly (needs ``N > D``; with ``N <= D`` they
    are only centred, and with ``N = 1`` left as drawn).

    Why: with raw draws the fixed-draw objective rewards stretching q along
    the directions in which the draws happen to be spread too little — for a
    Gaussian target it depends on ε only through these two moments, and its
    minimiser is off by ``L ε̄`` in the mean and by the sample covariance in
    the covariance (for D = 7, N = 16 the sample eigenvalues span about
    [0.1, 2.8], i.e. stds off by up to 3×). With standardised draws a
    Gaussian target is recovered exactly, and the estimate stays unbiased to
    second order for smooth targets.
    """
    eps = rng.standard_normal((k, d, n))
    if n == 1:
        return eps
    eps = eps - eps.mean(axis=2, keepdims=True)
    if n <= d:
        return eps
    for m in range(k):
        cov = eps[m] @ eps[m].T / n
        vals, vecs = np.linalg.eigh(cov)
        eps[m] = (vecs / np.sqrt(vals)) @ vecs.T @ eps[m]
    return eps


def box_spread_mixture(low: np.ndarray, high: np.ndarray, k: int, min_std: float,
                       rng: np.random.Generator) -> GaussianMixture:
    """Spread ``k`` equal-weight components over the box ``[low, high]`` ``(D,)``.

    Means: a Latin hypercube (one mean per stratum of every axis, at a
    random position inside it). Covariances: diagonal with std
    ``(high - low) / (2 K^(1/D))`` per axis (clipped below by ``min_std``).
    """
    d = len(low)
    strata = np.stack([rng.permutation(k) for _ in range(d)], axis=1)
    unit = (strata + rng.uniform(0.0, 1.0, size=(k, d))) / k
    means = low + unit * (high - low)
    std = np.maximum((high - low) / (2.0 * k ** (1.0 / d)), min_std)
    covariances = np.tile(np.diag(std**2), (k, 1, 1))
    return GaussianMixture(weights=np.full(k, 1.0 / k), means=means, covariances=covariances)

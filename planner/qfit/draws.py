"""The fixed draws of the q fit: standard normal, standardised per component."""

from __future__ import annotations

import numpy as np

__all__ = ["moment_matched_draws"]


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

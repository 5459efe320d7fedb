"""Finite differences shared by the tests that check Hessians handed to IPOPT."""

from __future__ import annotations

import numpy as np


def second_differences(f, x, h):
    """Central second differences of a scalar ``f`` at ``x``: ``(D, D)``, symmetric.

    ``H_ij = [f(x+h e_i+h e_j) - f(x+h e_i-h e_j) - f(x-h e_i+h e_j) + f(x-h e_i-h e_j)] / 4h²``.
    """
    x = np.asarray(x, dtype=float)
    d = len(x)
    E = h * np.eye(d)
    H = np.empty((d, d))
    for i in range(d):
        for j in range(i, d):
            H[i, j] = H[j, i] = (f(x + E[i] + E[j]) - f(x + E[i] - E[j]) - f(x - E[i] + E[j])
                                 + f(x - E[i] - E[j])) / (4 * h * h)
    return H

"""The outcome of one reverse-KL fit."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from models.mixtures import GaussianMixture

__all__ = ["QFitResult"]


@dataclass(frozen=True)
class QFitResult:
    """Outcome of one reverse-KL fit.

    Attributes:
        q: The fitted mixture.
        kl: Final estimate of ``KL(q || p̃)`` (up to ``log Z``) with the fixed draws.
        kl_history: The estimate after the initialisation, after the
            frozen-weights phase and (if weights are free) after the free phase.
        entropy: Quadratic Rényi entropy ``H2(q)`` (math.md §5).
        iterations: IPOPT iterations summed over the phases.
        status: IPOPT status of each phase, joined by ``"; "``.
        seconds: Wall time of the fit.
    """

    q: GaussianMixture
    kl: float
    kl_history: tuple[float, ...]
    entropy: float
    iterations: int
    status: str
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable dictionary (arrays as nested lists)."""
        return {
            "q": {
                "weights": np.asarray(self.q.weights).tolist(),
                "means": np.asarray(self.q.means).tolist(),
                "covariances": np.asarray(self.q.covariances).tolist(),
            },
            "kl": float(self.kl),
            "kl_history": [float(v) for v in self.kl_history],
            "entropy": float(self.entropy),
            "iterations": int(self.iterations),
            "status": self.status,
            "seconds": float(self.seconds),
        }


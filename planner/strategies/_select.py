"""What the rollout-aware strategies that spread their batch share: their options and the spread ranking."""

from __future__ import annotations

import numpy as np

from ._options import check_float, check_int
from .base import QueryContext, QueryStrategy

__all__ = ["SpreadRolloutStrategy", "spread_order"]


def spread_order(X: np.ndarray, ranked: np.ndarray, k: int, radius: float, n: int) -> np.ndarray:
    """The first ``n`` of ``ranked`` with its first ``k`` spread out.

    The first ``k`` are taken greedily in the order of ``ranked``, skipping any
    row of ``X`` (scaled units) within ``radius`` of an earlier pick; the rest
    follow in ``ranked`` order.
    """
    picks: list[int] = []
    for i in ranked:
        if len(picks) == k:
            break
        if all(np.linalg.norm(X[i] - X[j]) >= radius for j in picks):
            picks.append(int(i))
    rest = [int(i) for i in ranked if int(i) not in picks]
    return np.array((picks + rest)[:n], dtype=int)


class SpreadRolloutStrategy(QueryStrategy):
    """A strategy that rolls the policy out from region-prior candidates and spreads its batch.

    Args:
        n_candidates: region-prior candidates rolled out per round.
        fallbacks: extra ranked queries after the first ``k``.
        radius: smallest distance between the picks of one batch, in units of the region's extent.
    """

    needs_model = True

    def __init__(self, n_candidates: int = 200, fallbacks: int = 4, radius: float = 0.125):
        self.n_candidates = check_int("n_candidates", n_candidates, minimum=1)
        self.fallbacks = check_int("fallbacks", fallbacks, minimum=0)
        self.radius = check_float("radius", radius, nonneg=True)

    def _candidates(self, context: QueryContext) -> tuple[np.ndarray, np.ndarray]:
        """``(C, X)``: ``n_candidates`` region-prior starts and the same in units of the region's extent."""
        C = np.asarray(context.sample(self.n_candidates), dtype=float)
        return C, context.scaled(C)

    def _rollouts(self, context: QueryContext):
        """``(C, X, out, fail)``: :meth:`_candidates`, the planning model's recorded rollouts of the executed
        policy from them and the ``(n_candidates,)`` mask of the predicted failures."""
        C, X = self._candidates(context)
        out = context.model.simulate(context.rollout_policy, C, record=True)
        return C, X, out, ~np.asarray(out.success, dtype=bool)

    def _order(self, X: np.ndarray, score: np.ndarray, k: int) -> np.ndarray:
        """The ``k + fallbacks`` best by ``score`` (stable), the first ``k`` spread by ``radius``."""
        return spread_order(X, np.argsort(-score, kind="stable"), k, self.radius, k + self.fallbacks)

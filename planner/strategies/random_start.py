"""The baseline: uniformly random feasible starts."""

from __future__ import annotations

import numpy as np

from ._options import check_int
from .base import QueryContext, QueryStrategy, StrategyResult

__all__ = ["RandomStrategy"]


class RandomStrategy(QueryStrategy):
    """``k + fallbacks`` starts drawn from the region prior (uniform on the feasible set).

    Args:
        fallbacks: extra starts returned after the first ``k``, offered when
            the teacher cannot serve one.
    """

    name = "random"

    def __init__(self, fallbacks: int = 9):
        self.fallbacks = check_int("fallbacks", fallbacks, minimum=0)

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        X = np.asarray(context.sample(k + self.fallbacks), dtype=float)
        return StrategyResult(queries=X, scores=np.zeros(len(X)))

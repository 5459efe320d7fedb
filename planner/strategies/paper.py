"""The paper's rule: the optimum reached from the highest-weight component of ``q``."""

from __future__ import annotations

import numpy as np

from .base import QueryContext, QueryStrategy, StrategyResult

__all__ = ["PaperStrategy"]


class PaperStrategy(QueryStrategy):
    """The reproduction row: the multi-start optima in the order the query problem ranks them.

    The queries are those of :meth:`planner.query.QueryPlanner.plan` (the
    optimum from each component of ``q``, highest weight first), followed by
    its remaining ranked candidates as fallbacks; the score is ``log p̃(x)``.
    """

    name = "paper"
    needs_result = True

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        res = context.result
        picked = list(res.queries) + [c for c in res.candidates if c not in res.queries]
        return StrategyResult(
            queries=np.array([q.x for q in picked], dtype=float).reshape(len(picked), -1),
            scores=np.array([q.log_target for q in picked], dtype=float),
        )

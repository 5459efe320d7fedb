r"""Rollout-aware queries scored by the epistemic uncertainty met along the predicted path.

The paper's future work ("propagate uncertainties on the whole trajectory"):
roll the executed policy out in the task's planning model from region-prior
candidates; a start predicted to fail scores

.. math::
    \mathrm{score}(c) = \max_t H_2\big(p_\mathrm{ep}(u \mid x_t)\big),

the largest epistemic quadratic Rényi entropy along its predicted path
:math:`x_0 = c, x_1, \dots`; starts predicted to succeed score nothing.
A batch of :math:`k` is taken greedily in score order, skipping starts within
``radius`` (in units of the region's extent) of an earlier pick, so that the
batch does not ask :math:`k` times for the same neighbourhood; the fallbacks
follow in plain score order. Its learning curves: docs/benchmarks.md.
"""

from __future__ import annotations

import numpy as np

from models.entropy import renyi2

from ._select import SpreadRolloutStrategy
from .base import QueryContext, StrategyResult

__all__ = ["RolloutUncertaintyStrategy"]


class RolloutUncertaintyStrategy(SpreadRolloutStrategy):
    """Failing starts ranked by the largest epistemic entropy on their predicted path (options:
    :class:`~planner.strategies._select.SpreadRolloutStrategy`)."""

    name = "rollout_uncertainty"

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        C, X, out, fail = self._rollouts(context)
        score = np.full(len(C), -np.inf)
        for i in np.flatnonzero(fail):
            h = renyi2(context.policy.condition(out.paths[i]).moment_matched("epistemic"))
            score[i] = float(np.max(h))
        order = self._order(X, score, k)
        # starts predicted to succeed come last, in draw order, with score 0
        return StrategyResult(queries=C[order], scores=np.where(np.isfinite(score[order]), score[order], 0.0),
                              info={"predicted_success": float(np.mean(~fail))})

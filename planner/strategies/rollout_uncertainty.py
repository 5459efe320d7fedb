r"""Rollout-aware queries scored by the epistemic uncertainty met along the predicted path.

The paper's future work ("propagate uncertainties on the whole trajectory"):
roll the executed policy out in the task's planning model from region-prior
candidates; a start predicted to fail scores

.. math::
    \mathrm{score}(c) = \max_t H_2\big(p_\mathrm{ep}(u \mid x_t)\big),

the largest epistemic quadratic Rényi entropy along its predicted path
:math:`x_0 = c, x_1, \dots`; starts predicted to succeed score nothing.
Measured beside :mod:`.coverage` in the learning-curve benchmark.
"""

from __future__ import annotations

import numpy as np

from models.entropy import renyi2

from ._options import check_int
from .base import QueryContext, QueryStrategy, StrategyResult

__all__ = ["RolloutUncertaintyStrategy"]


class RolloutUncertaintyStrategy(QueryStrategy):
    """Failing starts ranked by the largest epistemic entropy on their predicted path.

    Args:
        n_candidates: region-prior candidates rolled out per round.
        fallbacks: extra ranked queries after the first ``k``.
    """

    name = "rollout_uncertainty"
    needs_model = True

    def __init__(self, n_candidates: int = 200, fallbacks: int = 4):
        self.n_candidates = check_int("n_candidates", n_candidates, minimum=1)
        self.fallbacks = check_int("fallbacks", fallbacks, minimum=0)

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        C = np.asarray(context.sample(self.n_candidates), dtype=float)
        out = context.model.simulate(context.rollout_policy, C, record=True)
        fail = ~np.asarray(out.success, dtype=bool)
        score = np.full(len(C), -np.inf)
        for i in np.flatnonzero(fail):
            h = renyi2(context.policy.condition(out.paths[i]).moment_matched("epistemic"))
            score[i] = float(np.max(h))
        order = np.argsort(-score, kind="stable")[: k + self.fallbacks]
        # starts predicted to succeed come last, in draw order, with score 0
        return StrategyResult(queries=C[order], scores=np.where(np.isfinite(score[order]), score[order], 0.0),
                              info={"predicted_success": float(np.mean(~fail))})

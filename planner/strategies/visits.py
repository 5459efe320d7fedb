r"""Rollout-aware queries where the most predicted failures pass.

Each round the executed policy is rolled out, in the task's planning model,
from :math:`M` region-prior candidates :math:`c_j`; :math:`F` are the starts
predicted to fail and :math:`x_{j,0} = c_j, x_{j,1}, \dots` the predicted path
of :math:`c_j` in the policy's state space. A failing candidate scores the
number of failing paths that come within ``reach`` of it,

.. math::
    \mathrm{score}(c_i) = \Big|\Big\{ j \in F :
        \min_t \big\lVert (x_{j,t} - x_{i,0}) \oslash s \big\rVert \le r \Big\}\Big|,
    \qquad i \in F,

(its own path included, so every failure scores at least 1), with :math:`s`
the region's extent when the state is the start (2D), else the extent of the
candidates' first states (the Panda's task-space states are cup poses, its
starts joint configurations). The option ``reach`` is stated for a 2-D state;
in :math:`d` dimensions :math:`r` is the radius whose ball covers the same
fraction of the scaled region (:func:`~planner.strategies._reach.reach_in`:
0.2 in the Panda's 4-D cup poses for the default 0.05), without which the
count is 1 for almost every candidate of a 4-D pool and the score is the
novelty factor alone, the failure farthest from the demonstrations. A demonstration from a start teaches the way
from there to the goal, so it repairs every failing rollout that passes
through its neighbourhood: the states the executed policy actually visits on
its way to a failure, weighted by how many failures visit them (the idea
behind DAgger's "train on the learner's own state distribution").

With ``novelty`` (the default) the count is multiplied by the candidate's
distance to the nearest demonstrated state, in the same units,

.. math::
    \mathrm{score}(c_i) \;\leftarrow\; \mathrm{score}(c_i)\,
        \min_m \big\lVert (x_{i,0} - d_m) \oslash s \big\rVert ,

because the trunk that every failing path shares is where the demonstrations
already are (the maze: without it, 6 of 15 queries of a seed asked for the
same spot on the demonstrated trunk). The epistemic entropy itself is not used:
it ranks far-away starts first, whose long demonstrations re-partition the
mixture before they repair anything (the maze's early rounds).

The pool is larger than the other rollout strategies' (500 region-prior candidates by default,
against 200): a start whose predicted path is long and rare (the maze's far lane) is only among
the candidates, and only counted as a place failing paths pass, if the pool covers it (the
``visits@n_candidates=200`` rows of docs/benchmarks.md). A kind's own count (the Panda's ``n_candidates``) replaces it.

Ties keep the candidates' draw order; predicted successes rank after every
failure (score 0). A batch of :math:`k` is spread out like
:class:`~planner.strategies.RolloutUncertaintyStrategy`'s (``radius``). When
every candidate is predicted to succeed, the strategy falls back to the
candidates farthest from every demonstrated state (and from each other).
``info["predicted_success"]`` is the fraction of candidates predicted to succeed.
The default strategy where the task has a planning model (learning curves:
docs/benchmarks.md).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ._options import check_bool, check_float
from ._reach import reach_in
from ._select import SpreadRolloutStrategy
from .base import QueryContext, StrategyResult
from .coverage import farthest_first

__all__ = ["VisitsStrategy"]


class VisitsStrategy(SpreadRolloutStrategy):
    """The predicted failure most failing paths pass near (module docstring).

    Args:
        reach: how near a path must come to a candidate's state to count, in units of the
            extent ``s``, for a 2-D state; a ``d``-D state uses :func:`~planner.strategies._reach.reach_in`,
            the radius that covers the same fraction of the scaled region (module docstring).
        novelty: multiply the count by the distance to the nearest demonstrated state.
        n_candidates: region-prior candidates rolled out per round (500: the module docstring).
        fallbacks, radius: as :class:`~planner.strategies._select.SpreadRolloutStrategy`.
    """

    name = "visits"

    def __init__(self, n_candidates: int = 500, fallbacks: int = 4, radius: float = 0.125, reach: float = 0.05,
                 novelty: bool = True):
        super().__init__(n_candidates, fallbacks, radius)
        self.reach = check_float("reach", reach, nonneg=True)
        self.novelty = check_bool("novelty", novelty)

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        C, X, out, fail = self._rollouts(context)
        info = {"predicted_success": float(np.mean(~fail)), "fallback": None}
        if not fail.any():  # nothing to repair: farthest from the demonstrations
            order = farthest_first(X, context.scaled(context.demonstrated_starts(C.shape[1])), k + self.fallbacks)
            info["fallback"] = "farthest from the demonstrations"
            return StrategyResult(queries=C[order], scores=np.zeros(len(order)), info=info)
        score = self._scores(context, C, out.paths, fail)
        order = self._order(X, score, k)
        return StrategyResult(queries=C[order], scores=score[order], info=info)

    def _scores(self, context: QueryContext, C: np.ndarray, paths, fail: np.ndarray) -> np.ndarray:
        """The module docstring's score of every candidate (0 for a predicted success)."""
        F = np.flatnonzero(fail)
        scale = self._scale(context, C, paths)
        trails = [np.asarray(paths[j], dtype=float) / scale for j in F]
        owner = np.concatenate([np.full(len(p), n) for n, p in enumerate(trails)])
        tree = cKDTree(np.concatenate(trails))
        firsts = np.array([p[0] for p in trails])
        score = np.zeros(len(C))
        for n, hits in enumerate(tree.query_ball_point(firsts, reach_in(self.reach, firsts.shape[1]))):
            score[F[n]] = len(np.unique(owner[hits]))
        demonstrated = np.asarray(context.demonstrated, dtype=float)
        if self.novelty and demonstrated.ndim == 2 and len(demonstrated) and demonstrated.shape[1] == firsts.shape[1]:
            score[F] *= cKDTree(demonstrated / scale).query(firsts)[0]
        return score

    @staticmethod
    def _scale(context: QueryContext, C: np.ndarray, paths) -> np.ndarray:
        """``s``: the region's extent where the state is the start, else the candidates' first states' extent."""
        first = np.array([np.asarray(p, dtype=float)[0] for p in paths])
        if first.shape[1] == C.shape[1]:
            return np.asarray(context.high, dtype=float) - np.asarray(context.low, dtype=float)
        extent = first.max(axis=0) - first.min(axis=0)
        return np.where(extent > 0, extent, 1.0)

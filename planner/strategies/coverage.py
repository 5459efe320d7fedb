r"""Rollout-aware queries: where the current policy is predicted to fail, most densely.

Each round the executed policy is rolled out, in the task's planning model,
from :math:`M` candidate starts :math:`c_j` drawn from the region prior. With :math:`f_j = 1` for a
predicted failure (collision, leaving the region, timeout) and distances
scaled by the region's extent,

.. math::
    \mathrm{score}(c_i) = f_i \sum_j f_j\,
        \mathbb{1}\Big[\big\lVert (c_i - c_j) \oslash (x_\mathrm{high} - x_\mathrm{low}) \big\rVert < r\Big],

the number of predicted failures within radius :math:`r` of a failing start.
A demonstration from the densest failing neighbourhood is the one most likely
to repair many starts at once. A batch of :math:`k` queries is chosen greedily
as a maximum coverage: after each pick the failures it covers no longer count.
When every candidate is predicted to succeed there is nothing left to repair
from the planning model's point of view, and the strategy falls back to the
candidates farthest from every demonstrated state (and from each other). The
queries do not depend on whether ``q`` was fitted this round.

``info["predicted_success"]`` is the fraction of region-prior candidates
predicted to succeed (the monitor of :class:`planner.loop.ActiveLearner`).
"""

from __future__ import annotations

import numpy as np

from ._options import check_float, check_int
from .base import QueryContext, QueryStrategy, StrategyResult

__all__ = ["CoverageStrategy", "greedy_coverage", "farthest_first"]


def greedy_coverage(X: np.ndarray, fail: np.ndarray, radius: float, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of up to ``k`` failing rows of ``X`` (scaled units), each covering the most uncovered failures.

    Returns:
        ``(indices, counts)``: the picks in order and how many failures each newly covered.
    """
    F = np.flatnonzero(fail)
    if len(F) == 0:
        return np.zeros(0, dtype=int), np.zeros(0)
    near = np.linalg.norm(X[F][:, None, :] - X[F][None, :, :], axis=-1) < radius
    uncovered = np.ones(len(F), dtype=bool)
    local, counts = [], []
    for _ in range(min(k, len(F))):
        cnt = near[:, uncovered].sum(axis=1)
        cnt[local] = -1  # never the same start twice
        best = int(np.argmax(cnt))
        if cnt[best] <= 0:
            break
        local.append(best)
        counts.append(float(cnt[best]))
        uncovered &= ~near[best]
    return F[np.array(local, dtype=int)], np.array(counts)


def farthest_first(X: np.ndarray, reference: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` rows of ``X``, each the farthest from ``reference`` and the earlier picks."""
    d = np.full(len(X), np.inf)
    if len(reference):
        d = np.min(np.linalg.norm(X[:, None, :] - reference[None, :, :], axis=-1), axis=1)
    picks = []
    for _ in range(min(k, len(X))):
        i = int(np.argmax(d))
        picks.append(i)
        d = np.minimum(d, np.linalg.norm(X - X[i], axis=-1))
        d[picks] = -np.inf
    return np.array(picks, dtype=int)


class CoverageStrategy(QueryStrategy):
    """Query the start whose neighbourhood holds the most predicted failures (module docstring).

    Args:
        n_candidates: region-prior candidates rolled out per round (``M``).
        radius: neighbourhood radius ``r`` in units of the region's extent.
        fallbacks: extra ranked queries after the first ``k``.
    """

    name = "coverage"
    needs_model = True

    def __init__(self, n_candidates: int = 200, radius: float = 0.125, fallbacks: int = 4):
        self.n_candidates = check_int("n_candidates", n_candidates, minimum=1)
        self.radius = check_float("radius", radius, positive=True)
        self.fallbacks = check_int("fallbacks", fallbacks, minimum=0)

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        C = np.asarray(context.sample(self.n_candidates), dtype=float)
        outcomes = context.model.simulate(context.rollout_policy, C)
        fail = ~np.asarray(outcomes.success, dtype=bool)
        scaled = context.scaled(C)
        n = k + self.fallbacks
        picks, counts = greedy_coverage(scaled, fail, self.radius, n)
        info = {"predicted_success": float(np.mean(~fail)), "n_predicted_failures": int(fail.sum()),
                "fallback": None}
        queries, scores = [C[picks]], [counts]
        if len(picks) < n:  # nothing (more) to repair: fall back as the module docstring says
            ref = [scaled[picks], context.scaled(context.demonstrated_starts(C.shape[1]))]
            left = np.setdiff1d(np.arange(len(C)), picks)
            X = C[left[farthest_first(scaled[left], np.concatenate(ref), n - len(picks))]]
            info["fallback"] = "farthest from the demonstrations"
            queries.append(X)
            scores.append(np.zeros(len(X)))
        return StrategyResult(queries=np.concatenate(queries), scores=np.concatenate(scores), info=info)

r"""Rollout-aware queries as IPOPT solutions of the planner: where predicted failing paths concentrate.

Each round the executed policy is rolled out in the task's planning model from :math:`M` region-prior
candidates (as :class:`~planner.strategies.VisitsStrategy`), and the planner's target is

.. math::
    \log \tilde p(x) = \rho_F(x) + \nu(x) + \phi_F(x) + \beta \log p_\mathrm{sim}(x) + \text{the task's barriers},

where :math:`\rho_F` is the smooth density of the states the predicted-failing paths visit
(:class:`~planner.terms.FailureVisitDensity`: about the number of failing paths that pass within
``reach`` of :math:`x`) and :math:`\nu` the log of a smooth distance to the nearest demonstrated state
(:class:`~planner.terms.Novelty`, width ``reach / 2``): the logarithm of ``visits``' score, count × distance,
made smooth, and :math:`\phi_F \le 0` the log of the smoothed share of nearby candidates predicted to fail
(:class:`~planner.terms.FailureShare`, on the query, option ``own_failure``), which keeps an optimum where the
policy is predicted to fail (without it the optima drift onto the demonstrated trunk that every failing path
shares). They replace the information density of the task's own query problem
(:meth:`planning_problem`); the region prior, the barriers and every hard constraint are the task's
(on the Panda the two terms live at the policy's state, the cup pose, through
:class:`~planner.terms.MappedTerm`, while the query stays a joint configuration). Distances are in units of
``visits``' extent :math:`s`.

The multistart IPOPT starts from the components of ``q`` (its reverse-KL fit to this target), the planner's
uniform extra starts and the ``seeds`` best candidates by ``visits``' score (spread by ``radius``), so each of
``visits``' choices is moved to a converged feasible optimum of the target. The queries are the distinct
converged optima that pass the task's exact feasibility check, best target first, the first ``k`` at least
``radius`` apart where possible.

When no candidate is predicted to fail, :math:`\rho_F = \log\varepsilon` is constant and the queries are the
optima of the novelty and the region prior, started also from the candidates farthest from the demonstrated
states (``info["fallback"]`` says so). When no run reaches a feasible optimum, the queries are ``visits``'
ranking, labelled ``info["fallback"]`` with the planner's error.

``info``: ``predicted_success`` (of the candidates), ``fallback``, ``n_optima``, ``seeded_by`` (what started
the first query's run: ``"candidate"``, ``"q"`` or ``"uniform"``), ``moved`` (the scaled distance from that
candidate to the optimum, when a candidate started it) and ``predicted_success_at_queries`` (of the first
``k`` queries, by the planning model). Math: docs/math.md §14.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from models.errors import InvalidInputError, SolverError

from ..terms.failure_share import FailureShare
from ..terms.failure_visits import FailureVisitDensity
from ..terms.information_density import InformationDensity
from ..terms.mapped import MappedTerm
from ..terms.novelty import Novelty
from ._options import check_bool, check_float, check_int
from ._reach import reach_in
from ._select import spread_order
from .base import QueryContext, StrategyResult
from .coverage import farthest_first
from .visits import VisitsStrategy

__all__ = ["PlannedStrategy"]


class PlannedStrategy(VisitsStrategy):
    """The optima of a rollout-aware target under the task's constraints (module docstring).

    Args:
        n_candidates, fallbacks, radius, reach, novelty: as :class:`~planner.strategies.VisitsStrategy`
            (``reach`` > 0: also the density's kernel width; ``novelty``: include :math:`\\nu`).
        seeds: the best-scored candidates that also start IPOPT.
        max_centres: the density's fixed number of centres; max_states: the novelty's fixed number of states.
        floor: the density's :math:`\\varepsilon`, in failing paths.
        own_failure: include :math:`\\phi`, the share of nearby candidates predicted to fail.
        rank: the order of the optima: ``"target"`` (their log target) or ``"visits"`` (each optimum's
            :class:`~planner.strategies.VisitsStrategy` score as a start, among the candidates' and the
            optima's predicted paths; ties by the log target).
    """

    name = "planned"
    needs_planner = True

    def __init__(self, n_candidates: int = 500, fallbacks: int = 4, radius: float = 0.125, reach: float = 0.05,
                 novelty: bool = True, seeds: int = 8, max_centres: int = 2000, max_states: int = 1000,
                 floor: float = 0.01, own_failure: bool = True, rank: str = "visits"):
        super().__init__(n_candidates, fallbacks, radius, check_float("reach", reach, positive=True),
                         check_bool("novelty", novelty))
        self.seeds = check_int("seeds", seeds, minimum=0)
        self.max_centres = check_int("max_centres", max_centres, minimum=1)
        self.max_states = check_int("max_states", max_states, minimum=1)
        self.floor = check_float("floor", floor, positive=True)
        self.own_failure = check_bool("own_failure", own_failure)
        if rank not in ("target", "visits"):
            raise InvalidInputError(f"strategy option 'rank' must be 'target' or 'visits', got {rank!r}")
        self.rank = rank

    def planning_problem(self, problem):
        """``problem`` with its information density replaced by the failure-visit density and the novelty
        (on the same feature map when it is a :class:`~planner.terms.MappedTerm`), and with ``own_failure``
        the failure share on the query.

        Raises:
            InvalidInputError: the problem has no information-density term, or more than one.
        """
        terms, replaced = [], 0
        for t in problem.terms:
            inner, features = (t.term, t.feature_map) if isinstance(t, MappedTerm) else (t, None)
            if not isinstance(inner, InformationDensity):
                terms.append(t)
                continue
            replaced += 1
            reach = reach_in(self.reach, inner.input_dim)
            new = [FailureVisitDensity(inner.input_dim, reach, self.max_centres, self.floor)]
            if self.novelty:
                new.append(Novelty(inner.input_dim, 0.5 * reach, self.max_states))
            terms.extend(n if features is None else MappedTerm(n, features, name=n.name) for n in new)
        if replaced != 1:
            raise InvalidInputError(f"strategy {self.name!r} replaces one information-density term of the query "
                                    f"problem; this one has {replaced}")
        if self.own_failure:
            terms.append(FailureShare(len(problem.low), reach_in(self.reach, len(problem.low)), self.n_candidates,
                                      self.floor))
        return dataclasses.replace(problem, terms=tuple(terms))

    @staticmethod
    def _terms(planner) -> tuple[FailureVisitDensity, Novelty | None, FailureShare | None]:
        """The density, the novelty and the failure share among the planner's terms (inside their feature maps)."""
        inner = [t.term if isinstance(t, MappedTerm) else t for t in planner.target.terms]
        density = next(t for t in inner if isinstance(t, FailureVisitDensity))
        return (density, next((t for t in inner if isinstance(t, Novelty)), None),
                next((t for t in inner if isinstance(t, FailureShare)), None))

    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        self._check(context, k)
        C, X, out, fail = self._rollouts(context)
        info = {"predicted_success": float(np.mean(~fail)), "fallback": None}
        scale = self._scale(context, C, out.paths)
        density, novelty, share = self._terms(context.planner)
        density.set_paths([out.paths[j] for j in np.flatnonzero(fail)], scale)
        if share is not None:
            share.set_candidates(C, fail, np.asarray(context.high, dtype=float) - np.asarray(context.low, dtype=float))
        demonstrated = np.asarray(context.demonstrated, dtype=float)
        if novelty is not None and demonstrated.ndim == 2 and len(demonstrated) and demonstrated.shape[1] == novelty.dim:
            novelty.set_states(demonstrated, scale)
        if fail.any():
            score = self._scores(context, C, out.paths, fail)
            failing = np.argsort(-score, kind="stable")[: int(fail.sum())]
            seeds = spread_order(X, failing, self.seeds, self.radius, self.seeds)
        else:
            seeds = farthest_first(X, context.scaled(context.demonstrated_starts(C.shape[1])), self.seeds)
            info["fallback"] = "no predicted failure: the optima of the novelty and the region prior"
        try:
            res = context.plan(C[seeds] if len(seeds) else None)
        except SolverError as exc:
            info["fallback"] = f"visits' ranking: the planner found no feasible optimum ({exc})"
            order = (self._order(X, self._scores(context, C, out.paths, fail), k) if fail.any()
                     else farthest_first(X, context.scaled(context.demonstrated_starts(C.shape[1])), k + self.fallbacks))
            return StrategyResult(queries=C[order], scores=np.zeros(len(order)), info=info)
        Q = np.array([c.x for c in res.candidates], dtype=float)
        ranked = np.arange(len(Q))  # the planner's order: by log target
        key = np.array([c.log_target for c in res.candidates], dtype=float)  # the score of the order
        on = None  # the optima's own rollouts, where the order needs them
        if self.rank == "visits" and fail.any():
            on = context.model.simulate(context.rollout_policy, Q, record=True)
            pool_fail = np.concatenate([fail, ~np.asarray(on.success, dtype=bool)])
            score = self._scores(context, np.vstack([C, Q]), list(out.paths) + list(on.paths), pool_fail)[len(C):]
            ranked = np.argsort(-score, kind="stable")
            key = score
            info["visits_score"] = float(score[ranked[0]])
        order = spread_order(context.scaled(Q), ranked, k, self.radius, k + self.fallbacks)
        first = res.candidates[order[0]]
        given = [-2 - s for s in first.seeds if s <= -2]
        info["n_optima"] = len(Q)
        info["seeded_by"] = "candidate" if given else "q" if any(s >= 0 for s in first.seeds) else "uniform"
        if given:
            info["moved"] = float(np.linalg.norm(context.scaled(Q[order[0]]) - X[seeds[given[0]]]))
        reached = (np.asarray(on.success, dtype=bool)[order[:k]] if on is not None
                   else context.model.simulate(context.rollout_policy, Q[order[:k]]).success)
        info["predicted_success_at_queries"] = float(np.mean(reached))
        return StrategyResult(queries=Q[order], scores=key[order], info=info)

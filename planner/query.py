"""Planning query points: q-fit, multi-start IPOPT, feasibility filtering, ranking.

The library entry point is :class:`QueryPlanner` (build once, :meth:`QueryPlanner.plan`
after every refit) or the one-shot :func:`plan_queries`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from models.entropy import renyi2
from models.errors import InvalidInputError, SolverError
from models.mixtures import GaussianMixture

from .constraints.base import Constraint
from .multistart import LocalSolution, MultiStartSolver
from .parallel import resolve_jobs
from .qfit import QFitResult, ReverseKLFit
from .target import Target
from .terms.base import Term

__all__ = ["Query", "QueryResult", "QueryPlanner", "plan_queries", "gmm_to_dict"]


def gmm_to_dict(q: GaussianMixture) -> dict:
    return {"weights": q.weights.tolist(), "means": q.means.tolist(), "covariances": q.covariances.tolist()}


@dataclass(frozen=True)
class Query:
    """One proposed query point (an initial state for the next demonstration).

    Attributes:
        x: the query state.
        log_target: ``log p̃(x)``; terms: each term's value at ``x``.
        component: index of the ``q`` component whose mean seeded the run (``-1``: a uniform extra
            start; ``-2 - i``: the ``i``-th start given to :meth:`QueryPlanner.plan`);
            component_weight: its mixing weight (0 for a start that is no component).
        status, iterations: IPOPT's return status and iteration count.
        margin: feasibility margin: the smallest slack of the NLP's rows, or the
            task's own exact check when one was given (``>= 0`` is feasible).
        rank: position by ``log_target`` among the distinct candidates (0 = best).
        seeds: every component whose run ended at this point.
    """

    x: tuple[float, ...]
    log_target: float
    component: int
    component_weight: float
    status: str
    iterations: int
    margin: float
    rank: int
    terms: dict = field(default_factory=dict)
    seeds: tuple[int, ...] = ()

    def to_dict(self) -> dict:
        return {
            "x": list(self.x),
            "log_target": self.log_target,
            "component": self.component,
            "component_weight": self.component_weight,
            "status": self.status,
            "iterations": self.iterations,
            "margin": self.margin,
            "rank": self.rank,
            "terms": dict(self.terms),
            "seeds": list(self.seeds),
        }


@dataclass(frozen=True)
class QueryResult:
    """Everything one planning round produced (immutable, JSON-serialisable).

    Attributes:
        queries: the returned queries, the first from the highest-weight
            component that reached a feasible optimum (the paper's rule).
        candidates: every distinct feasible converged optimum, best first.
        q: the fitted GMM approximation of the target; q_entropy: ``H2(q)``;
            q_kl: the final reverse-KL estimate.
        n_starts, n_failed: runs started and runs rejected (not converged or infeasible).
        timings: seconds per stage.
    """

    queries: tuple[Query, ...]
    candidates: tuple[Query, ...]
    q: GaussianMixture
    q_entropy: float
    q_kl: float
    n_starts: int
    n_failed: int
    timings: dict
    rejected: tuple[dict, ...] = ()

    @property
    def best(self) -> Query:
        """The candidate with the highest ``log_target``."""
        return self.candidates[0]

    def to_dict(self) -> dict:
        return {
            "queries": [q.to_dict() for q in self.queries],
            "candidates": [q.to_dict() for q in self.candidates],
            "q": gmm_to_dict(self.q),
            "q_entropy": self.q_entropy,
            "q_kl": self.q_kl,
            "n_starts": self.n_starts,
            "n_failed": self.n_failed,
            "timings": dict(self.timings),
            "rejected": list(self.rejected),
        }

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)


class QueryPlanner:
    """Builds the q-fit and the multi-start NLP once; :meth:`plan` reruns them.

    Args:
        terms: the terms of ``log p̃``.
        constraints: the NLP's feasibility constraints.
        low, high: the query region (box bounds of the NLP, and where ``q``
            is initialised).
        n_components: number of ``q`` components (= IPOPT starts from them).
        n_draws: fixed reparameterisation draws per component.
        extra_starts: additional uniformly random starts in the box.
        seed: seeds the draws, the initial ``q`` and the extra starts.
        feasibility: optional exact check ``x -> margin`` independent of the
            NLP (e.g. the task's exact signed distance); a candidate with a
            negative margin is rejected.
        dedup_tol: two optima closer than ``dedup_tol · |high - low|`` are one.
        qfit_options, solver_options: passed to :class:`~planner.qfit.ReverseKLFit`
            and :class:`~planner.multistart.MultiStartSolver`.
        n_jobs: cores to use (default: all this process may run on): threads
            for the q fit's batched target, forked processes for the IPOPT
            starts. Results do not depend on it; ``n_jobs=1`` keeps every run
            in this process (e.g. when a numeric constraint holds a resource
            that must not cross a fork).
    """

    def __init__(
        self,
        terms: Sequence[Term],
        constraints: Sequence[Constraint],
        low,
        high,
        *,
        n_components: int = 6,
        n_draws: int = 16,
        extra_starts: int = 0,
        seed: int = 0,
        feasibility: Callable[[np.ndarray], float] | None = None,
        dedup_tol: float = 1e-3,
        qfit_options: dict | None = None,
        solver_options: dict | None = None,
        n_jobs: int | None = None,
    ):
        t0 = time.perf_counter()
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        if self.low.ndim != 1 or self.low.shape != self.high.shape or np.any(self.high <= self.low):
            raise InvalidInputError("low and high must be 1-D of the same length with high > low")
        self.n_jobs = resolve_jobs(n_jobs)
        self.target = Target(terms, dim=self.low.shape[0])
        self.solver = MultiStartSolver(self.target, constraints, self.low, self.high, **(solver_options or {}))
        self.qfit = ReverseKLFit(
            self.target.function,
            dim=self.target.dim,
            n_components=n_components,
            n_draws=n_draws,
            seed=seed,
            n_params=self.target.n_params,
            target_value_and_gradient=self.target.value_and_gradient,
            target_value_gradient_hessian=self.target.value_gradient_hessian,
            **(qfit_options or {}),
        )
        self.n_components = int(n_components)
        self.extra_starts = int(extra_starts)
        self.seed = int(seed)
        self.feasibility = feasibility
        self.dedup_tol = float(dedup_tol)
        self.build_seconds = time.perf_counter() - t0
        self._init_q = self.qfit.init_from_bounds(self.low, self.high, np.random.default_rng(seed))

    def initial_q(self) -> GaussianMixture:
        """The ``q`` the first round starts from (spread over the region)."""
        return self._init_q

    def plan(self, n_queries: int = 1, init_q: GaussianMixture | None = None, round_index: int = 0,
             starts: np.ndarray | None = None) -> QueryResult:
        """Fit ``q`` (warm-started from ``init_q``), run IPOPT from its means, rank the optima.

        ``starts (S, D)``: further IPOPT starts after q's means and the uniform extra ones (e.g. a
        strategy's best scored candidates); their runs are seeded ``-2 - i``.

        Raises:
            SolverError: no start reached a feasible converged optimum.
        """
        if n_queries < 1:
            raise InvalidInputError(f"n_queries must be >= 1, got {n_queries}")
        timings = {"build": self.build_seconds}
        t0 = time.perf_counter()
        p = self.target.parameters()
        timings["parameters"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        fit: QFitResult = self.qfit.fit(p, init=init_q if init_q is not None else self._init_q)
        timings["q_fit"] = time.perf_counter() - t0
        q = fit.q

        order = np.argsort(-q.weights, kind="stable")
        x0s = [q.means[k] for k in order]
        seeds = [int(k) for k in order]
        if self.extra_starts:
            rng = np.random.default_rng([self.seed, round_index])
            extra = rng.uniform(self.low, self.high, size=(self.extra_starts, self.target.dim))
            x0s.extend(extra)
            seeds.extend([-1] * self.extra_starts)
        if starts is not None:
            given = np.atleast_2d(np.asarray(starts, dtype=float))
            if given.shape[1] != self.target.dim:
                raise InvalidInputError(f"starts must have {self.target.dim} columns, got shape {given.shape}")
            x0s.extend(given)
            seeds.extend(-2 - i for i in range(len(given)))
        t0 = time.perf_counter()
        runs = self.solver.solve(np.array(x0s), p, n_jobs=self.n_jobs)
        timings["multistart"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        candidates, rejected = self._select(runs, seeds, q, p)
        timings["select"] = time.perf_counter() - t0
        if not candidates:
            reasons = "; ".join(f"start {r['seed']}: {r['reason']}" for r in rejected)
            raise SolverError(f"no start reached a feasible converged optimum ({reasons})")
        # The paper's rule: the optimum reached from the highest-weight component first,
        # then the next distinct ones in order of their seeding weight.
        by_seed = sorted(candidates, key=lambda c: (-c.component_weight, c.rank))
        queries = tuple(by_seed[:n_queries])
        timings["total"] = sum(v for k, v in timings.items() if k != "build")
        return QueryResult(
            queries=queries,
            candidates=tuple(candidates),
            q=q,
            q_entropy=float(renyi2(q)),
            q_kl=float(fit.kl),
            n_starts=len(runs),
            n_failed=len(rejected),
            timings=timings,
            rejected=tuple(rejected),
        )

    def _select(self, runs: list[LocalSolution], seeds: list[int], q: GaussianMixture, p) -> tuple[list[Query], list[dict]]:
        scale = float(np.linalg.norm(self.high - self.low))
        kept: list[dict] = []
        rejected: list[dict] = []
        for run, seed in zip(runs, seeds):
            margin = run.margin if self.feasibility is None else float(self.feasibility(run.x))
            reason = ""
            if not run.converged:
                reason = f"IPOPT status {run.status}"
            elif not np.isfinite(run.log_target):
                reason = "non-finite log target"
            elif run.margin < -1e-6 or margin < 0:
                reason = f"infeasible (margin {margin:.3g})"
            if reason:
                rejected.append({"seed": seed, "x": run.x.tolist(), "reason": reason, "status": run.status})
                continue
            weight = float(q.weights[seed]) if seed >= 0 else 0.0
            for k in kept:
                if np.linalg.norm(k["run"].x - run.x) < self.dedup_tol * scale:
                    k["seeds"].append(seed)
                    if run.log_target > k["run"].log_target:
                        k["run"], k["margin"] = run, margin
                    if weight > k["weight"]:
                        k["seed"], k["weight"] = seed, weight
                    break
            else:
                kept.append({"run": run, "seed": seed, "weight": weight, "seeds": [seed], "margin": margin})
        kept.sort(key=lambda k: -k["run"].log_target)
        out = []
        for rank, k in enumerate(kept):
            run = k["run"]
            terms = {name: float(v[0]) for name, v in self.target.evaluate_terms(run.x[None], p).items()}
            out.append(
                Query(
                    x=tuple(float(v) for v in run.x),
                    log_target=run.log_target,
                    component=k["seed"],
                    component_weight=k["weight"],
                    status=run.status,
                    iterations=run.iterations,
                    margin=k["margin"],
                    rank=rank,
                    terms=terms,
                    seeds=tuple(k["seeds"]),
                )
            )
        return out, rejected


def plan_queries(
    terms: Sequence[Term],
    constraints: Sequence[Constraint],
    low,
    high,
    *,
    n_queries: int = 1,
    init_q: GaussianMixture | None = None,
    **planner_options,
) -> QueryResult:
    """One-shot query planning for any policy, terms and constraints.

    Example (a user's own policy and constraint)::

        from planner import plan_queries
        from planner.terms import InformationDensity, RegionPrior, ExpressionTerm
        from planner.constraints import NumericConstraint
        res = plan_queries([InformationDensity(policy), RegionPrior(lo, hi)],
                           [NumericConstraint(2, 1, 0.1, np.inf, fun=f, jac=J)], lo, hi)
        print(res.to_json())
    """
    planner = QueryPlanner(terms, constraints, low, high, **planner_options)
    return planner.plan(n_queries=n_queries, init_q=init_q)

"""The active-learning loop: plan a query, let the teacher demonstrate, refit, record."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Mapping, Protocol

import numpy as np

from models.bgmm import BGMMPolicy
from models.entropy import renyi2
from models.errors import ActiveBGMMError, InvalidInputError
from models.poe import LinearTracker, ProductOfExperts

from .problems import Problem, planner_kwargs
from .query import QueryPlanner, QueryResult

__all__ = ["World", "RoundRecord", "ActiveLearner", "STRATEGIES"]

STRATEGIES = ("active", "random")


class World(Protocol):
    """What the loop needs from a simulated task (e.g. ``robot.point2d.world.Point2DWorld``).

    Attributes:
        task: the task description.
        defaults: the task kind's settings: ``n_components`` (BGMM),
            ``q_components``, ``n_draws``, ``qfit_max_iter``, ``extra_starts`` and
            ``solver_options`` (the planner's, see :func:`planner.problems.planner_kwargs`).
    """

    task: object
    defaults: Mapping

    def query_problem(self, policy: BGMMPolicy, **options) -> Problem:
        """The task's query problem for ``policy`` (``options``: e.g. ``beta``)."""
        ...

    def initial_starts(self) -> np.ndarray: ...

    def demonstrate(self, start): ...

    def random_start(self, rng: np.random.Generator) -> np.ndarray: ...

    def stabilizer(self) -> LinearTracker: ...

    def success_rate(self, policy) -> float: ...


@dataclass(frozen=True)
class RoundRecord:
    """One row of ``history.json``.

    Attributes:
        iteration: 0 for the initial model, then one per new demonstration.
        n_demos: demonstrations the policy of this round was fitted on.
        query: the start the teacher demonstrates from next (``None`` when
            the loop ends or no feasible query was found).
        q_entropy: ``H2(q)`` of this round's target approximation.
        marginal_entropy: ``H2`` of the moment-matched BGMM marginal ``p(x)``.
        success_rate: PoE-policy rollouts from the held-out starts.
        seconds: wall time of the round (planning, evaluation, and the
            demonstration and refit that led to it).
    """

    iteration: int
    n_demos: int
    query: list | None
    q_entropy: float
    marginal_entropy: float
    success_rate: float
    seconds: float
    strategy: str
    log_target: float | None = None
    n_components: int = 0
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


class ActiveLearner:
    """Runs rounds of query → demonstration → refit on a :class:`World`.

    Args:
        world: the simulated task.
        strategy: ``"active"`` (the paper's query) or ``"random"`` (a uniformly
            random feasible start; ``q`` is still fitted, to monitor ``H2(q)``).
        seed: seeds the BGMM, the planner and the random strategy.
        n_components, q_components, n_draws: BGMM components, components of
            ``q`` and draws per component (default: ``world.defaults``).
        n_queries: queries returned per round (the first is demonstrated; the
            others are fallbacks when the teacher cannot serve it).
        problem_options: passed to ``world.query_problem`` (e.g. ``beta``).
        planner_options: passed to :class:`planner.query.QueryPlanner`, over
            the world's defaults (:func:`planner.problems.planner_kwargs`).
    """

    def __init__(
        self,
        world: World,
        *,
        strategy: str = "active",
        seed: int = 0,
        n_components: int | None = None,
        q_components: int | None = None,
        n_draws: int | None = None,
        n_queries: int = 3,
        problem_options: dict | None = None,
        planner_options: dict | None = None,
        policy_options: dict | None = None,
    ):
        if strategy not in STRATEGIES:
            raise InvalidInputError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        defaults = world.defaults
        n_components = n_components or defaults["n_components"]
        q_components = q_components or defaults["q_components"]
        n_draws = n_draws or defaults["n_draws"]
        self.world = world
        self.strategy = strategy
        self.seed = int(seed)
        self.n_queries = int(n_queries)
        self.rng = np.random.default_rng([self.seed, 7])
        self.policy = BGMMPolicy(n_components, random_state=self.seed, **(policy_options or {}))
        self.demonstrations = [world.demonstrate(s) for s in world.initial_starts()]
        self._fit()
        problem = world.query_problem(self.policy, **(problem_options or {}))
        opts = planner_kwargs(defaults)
        opts.update({"n_components": q_components, "n_draws": n_draws, "seed": self.seed,
                     "feasibility": problem.feasibility})
        opts.update(planner_options or {})
        self.planner = QueryPlanner(problem.terms, problem.constraints, problem.low, problem.high, **opts)
        self.tracker = world.stabilizer()
        self.results: list[QueryResult] = []
        self.history: list[RoundRecord] = []
        self.demonstrated_from: list[np.ndarray] = []

    def _fit(self) -> None:
        states = np.concatenate([d.states for d in self.demonstrations])
        actions = np.concatenate([d.actions for d in self.demonstrations])
        self.policy.fit(states, actions)

    @property
    def poe(self) -> ProductOfExperts:
        return ProductOfExperts(self.policy, self.tracker)

    def marginal_entropy(self) -> float:
        return float(renyi2(self.policy.state_marginal_.moment_matched()))

    def plan(self) -> QueryResult:
        init = self.results[-1].q if self.results else None
        res = self.planner.plan(n_queries=self.n_queries, init_q=init, round_index=len(self.results))
        self.results.append(res)
        return res

    def _demonstrate_next(self, res: QueryResult, notes: list, keep: bool = True) -> np.ndarray | None:
        """Ask the teacher; on failure, offer the next-ranked query (or the next random start).

        Every query the teacher cannot serve is noted with the reason. With
        ``keep=False`` the demonstration only validates the query (plan-only runs).
        """
        if self.strategy == "active":
            options = [np.array(q.x) for q in res.queries] + [
                np.array(c.x) for c in res.candidates if c not in res.queries
            ]
        else:
            options = [self.world.random_start(self.rng) for _ in range(10)]
        for x in options:
            try:
                demo = self.world.demonstrate(x)
            except ActiveBGMMError as exc:
                notes.append({"query": x.tolist(), "rejected": str(exc)})
                continue
            if keep:
                self.demonstrations.append(demo)
                self.demonstrated_from.append(x)
            return x
        return None

    def round(self, iteration: int, demonstrate: bool, carried_seconds: float = 0.0) -> RoundRecord:
        """Plan and evaluate the current model; optionally get the next demonstration and refit."""
        t0 = time.perf_counter()
        n_fit = len(self.demonstrations)
        notes: list = []
        res = self.plan()
        rate = self.world.success_rate(self.poe)
        x = None
        if demonstrate:
            x = self._demonstrate_next(res, notes)
        elif self.strategy == "active":  # plan only: the first query the teacher can serve (validated)
            x = self._demonstrate_next(res, notes, keep=False)
        query = None if x is None else x.tolist()
        # a random start is no candidate: evaluate the target there
        log_target = None if x is None else float(self.planner.target.evaluate(x[None])[0])
        rec = RoundRecord(
            iteration=iteration,
            n_demos=n_fit,
            query=query,
            q_entropy=res.q_entropy,
            marginal_entropy=self.marginal_entropy(),
            success_rate=rate,
            seconds=carried_seconds + time.perf_counter() - t0,
            strategy=self.strategy,
            log_target=log_target,
            n_components=int(self.policy.predictive_.n_components),
            notes=notes,
        )
        return rec

    def run(self, iterations: int, on_round: Callable[[RoundRecord], None] | None = None, progress: bool = False) -> list[RoundRecord]:
        """``iterations`` rounds of demonstration and refit; ``iterations + 1`` records.

        Record ``k`` describes the model fitted on the initial demonstrations
        plus ``k`` queried ones, and the query it asks for next.
        """
        if iterations < 0:
            raise InvalidInputError(f"iterations must be >= 0, got {iterations}")
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=iterations + 1, desc=f"{self.strategy} seed {self.seed}", unit="round", leave=False)
        carried = 0.0
        for it in range(iterations + 1):
            rec = self.round(it, demonstrate=it < iterations, carried_seconds=carried)
            self.history.append(rec)
            if on_round is not None:
                on_round(rec)
            t0 = time.perf_counter()
            if it < iterations:
                self._fit()
            carried = time.perf_counter() - t0
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{rec.success_rate:.2f}", H2q=f"{rec.q_entropy:.2f}")
        if bar is not None:
            bar.close()
        return self.history

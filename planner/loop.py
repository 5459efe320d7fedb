"""The active-learning loop: plan a query, let the teacher demonstrate, refit, record."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from models.bgmm import BGMMPolicy
from models.entropy import renyi2
from models.errors import ActiveBGMMError, InvalidInputError
from models.poe import ProductOfExperts

from .defaults import BATCH, FIT_SEEDS, FIT_WARM, MAX_REPRODUCTION_ERROR, N_QUERIES, SEED, STOP_AT
from .monitors import Monitors
from .kinds import STABILIZERS, auto_stabilizer, default_strategy, executed_tracker, kind_strategy_options, kind_tracker
from .parallel import resolve_jobs
from .problems import Problem, planner_kwargs
from .query import QueryPlanner, QueryResult
from .refit import fit_random_states, refit
from .resume import Resumable
from .strategies import STRATEGIES, QueryContext, QueryStrategy, StrategyResult, make_strategy, resolve_strategy
from .world import RoundRecord, World

__all__ = ["World", "RoundRecord", "ActiveLearner", "STRATEGIES", "STABILIZERS", "default_strategy",
           "auto_stabilizer", "kind_tracker"]

class ActiveLearner(Monitors, Resumable):
    """Runs rounds of query → demonstration → refit on a :class:`World`.

    Every round fits ``q`` (the paper's query problem, also the ``H2(q)``
    monitor), evaluates the policy on the held-out starts, asks the strategy
    for ranked queries and has the teacher demonstrate the first ``batch``
    it can serve.

    Args:
        world: the simulated task.
        strategy: a name of :data:`planner.strategies.STRATEGIES` (``paper``: the
            paper's query; ``random``: uniformly random feasible starts;
            ``coverage``; ...), an alias of one (:data:`planner.strategies.ALIASES`) or a :class:`QueryStrategy`.
            Default: :func:`default_strategy`.
        strategy_options: keyword options of the named strategy.
        seed: seeds the BGMM, the planner and the strategy's draws.
        n_components, q_components, n_draws: BGMM components, components of
            ``q`` and draws per component (default: ``world.defaults``).
        n_queries: queries the multi-start returns per round.
        batch: demonstrations per round (the strategy's first ``batch`` servable queries).
        stabilizer: one of :data:`STABILIZERS` (default: ``world.defaults["stabilizer"]``, else ``"auto"``).
        stop_at: the stopping rule's threshold on the monitor.
        max_reproduction_error: the stopping rule's bound on the fidelity monitor
            (:meth:`reproduction_error`, in the world's length units).
        monitor_starts: size of the fixed region-prior sample of the monitor (default
            ``world.defaults["monitor_starts"]``, else 200).
        evaluate: ``policy -> held-out success`` (default ``world.success_rate``).
        monitor_q: build the query planner, fit ``q`` and run the multi-start every round even when the
            strategy does not read them (its ``H2(q)`` is then recorded). By default only a strategy that
            needs the planner's result (``needs_result``) or runs it itself (``needs_planner``, on its own
            :meth:`~planner.strategies.QueryStrategy.planning_problem`) plans; the others never build it, and
            a planner failure cannot end their run.
        problem_options: passed to ``world.query_problem`` (e.g. ``beta``).
        planner_options: passed to :class:`planner.query.QueryPlanner`, over
            the world's defaults (:func:`planner.problems.planner_kwargs`). Its ``n_jobs``
            (default: all cores) is also :attr:`n_jobs`, the processes of the planning model's
            rollouts (its optional ``parallel``) and of the world's start draws (``random_starts``).
        policy_options: passed to :class:`models.bgmm.BGMMPolicy` (e.g. ``prune_dof=0``
            for the paper's all-components predictive).
        fit_seeds: BGMM initialisations per refit (default ``world.defaults["fit_seeds"]``, else
            :data:`~planner.defaults.FIT_SEEDS`): each refit fits the BGMM from :func:`fit_random_states`
            and keeps the fit whose executed policy the monitor predicts best (:meth:`_fit`). Needs a
            planning model; without one only the first is fitted.
        fit_warm: each refit also fits the BGMM warm-started from the last kept fit
            (:func:`planner.refit.refit` ``previous``), kept when the monitor predicts it strictly better
            (default ``world.defaults["fit_warm"]``, else :data:`~planner.defaults.FIT_WARM`). Needs a
            planning model.
        warm_fit: with ``fit_warm``, the ``"fit_warm"`` entry of the :meth:`state` this learner continues:
            its first fit is then warm-started as that learner's chain of fits would be
            (:meth:`~planner.resume.Resumable.warm_start`).
        demonstrations: the initial demonstrations (e.g. recorded ones read from
            files); default: the world's teacher demonstrates from ``world.initial_starts()``.
    """

    def __init__(
        self,
        world: World,
        *,
        strategy: str | QueryStrategy | None = None,
        strategy_options: dict | None = None,
        seed: int = SEED,
        n_components: int | None = None,
        q_components: int | None = None,
        n_draws: int | None = None,
        n_queries: int = N_QUERIES,
        batch: int = BATCH,
        stabilizer: str | None = None,
        stop_at: float = STOP_AT,
        max_reproduction_error: float = MAX_REPRODUCTION_ERROR,
        monitor_starts: int | None = None,
        evaluate: Callable | None = None,
        monitor_q: bool = False,
        problem_options: dict | None = None,
        planner_options: dict | None = None,
        policy_options: dict | None = None,
        demonstrations: list | None = None,
        fit_seeds: int | None = None,
        fit_warm: bool | None = None,
        warm_fit: dict | None = None,
    ):
        if strategy is None:
            strategy = default_strategy(world)
        if isinstance(strategy, str):
            strategy = resolve_strategy(strategy)
        strategy_options = kind_strategy_options(world, strategy, strategy_options)
        self.strategy = make_strategy(strategy, **strategy_options)
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise InvalidInputError(f"batch (demonstrations per round) must be an integer >= 1, got {batch!r}")
        if not (isinstance(stop_at, (int, float)) and 0.0 < stop_at <= 1.0):
            raise InvalidInputError(f"stop_at must be in (0, 1], got {stop_at!r}")
        if isinstance(max_reproduction_error, bool) or not (
                isinstance(max_reproduction_error, (int, float)) and 0.0 < max_reproduction_error < np.inf):
            raise InvalidInputError(f"max_reproduction_error must be finite and > 0, got {max_reproduction_error!r}")
        defaults = world.defaults
        stabilizer = defaults.get("stabilizer", "auto") if stabilizer is None else stabilizer
        if stabilizer not in STABILIZERS:
            raise InvalidInputError(f"stabilizer must be one of {STABILIZERS}, got {stabilizer!r}")
        n_components = defaults["n_components"] if n_components is None else n_components
        q_components = defaults["q_components"] if q_components is None else q_components
        n_draws = defaults["n_draws"] if n_draws is None else n_draws
        fit_seeds = defaults.get("fit_seeds", FIT_SEEDS) if fit_seeds is None else fit_seeds
        for key, value in (("n_components", n_components), ("q_components", q_components), ("n_draws", n_draws),
                           ("fit_seeds", fit_seeds)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InvalidInputError(f"{key} must be an integer >= 1, got {value!r}")
        self.world = world
        self.model = world.planning_model() if world.planning_model is not None else None
        self.n_jobs = resolve_jobs((planner_options or {}).get("n_jobs"))  # the planner's cores (default: all)
        if self.n_jobs > 1 and self.model is not None:
            self.model = self.model.parallel(self.n_jobs)  # the same rollouts, split over the cores
        if self.strategy.needs_model and self.model is None:
            raise InvalidInputError(
                f"strategy {self.strategy.name!r} needs the task's planning model; task kind "
                f"{world.task.kind!r} has none (try 'paper' or 'random')")
        self.seed = int(seed)
        self.n_queries = int(n_queries)
        self.batch = int(batch)
        self.stabilizer = stabilizer
        self.stop_at = float(stop_at)
        self.max_reproduction_error = float(max_reproduction_error)
        self.evaluate = world.success_rate if evaluate is None else evaluate
        self.monitor_q = bool(monitor_q)
        self.fit_seeds = int(fit_seeds)
        self._init_fit_warm(defaults.get("fit_warm", FIT_WARM) if fit_warm is None else fit_warm, warm_fit)
        self.rng = np.random.default_rng([self.seed, 7])
        self.monitor = None
        if self.model is not None:
            mrng = np.random.default_rng([self.seed, 11])
            if monitor_starts is None:
                monitor_starts = defaults.get("monitor_starts", 200)
            self.monitor = self._random_starts(mrng, int(monitor_starts))
        self.policy = BGMMPolicy(n_components, random_state=self.seed, **(policy_options or {}))
        if demonstrations is None:
            self.demonstrations = [world.demonstrate(s) for s in world.initial_starts()]
        else:
            self.demonstrations = list(demonstrations)
            if not self.demonstrations:
                raise InvalidInputError("demonstrations: need at least one demonstration")
        self._base_tracker = world.stabilizer()
        self.tracker, self.goal_ball = self._base_tracker, None
        self._fit()
        self._planner: QueryPlanner | None = None
        self._problem: Problem | None = None
        self._planner_args = (problem_options or {}, {"n_components": q_components, "n_draws": n_draws},
                              planner_options or {})
        self.results: list[QueryResult] = []
        self.strategy_results: list[StrategyResult] = []
        self.history: list[RoundRecord] = []
        self.demonstrated_from: list[np.ndarray] = []
        #: the ``q`` the next plan starts from when no round of this object has planned yet
        #: (a restored session's last ``q``), and the number of rounds planned before this object.
        self.warm_q = None
        self.rounds_before = 0
        #: the monitor (predicted success) of every round's fit so far, oldest first (also restored)
        self.monitor_trace: list[float] = []

    @property
    def problem(self) -> Problem:
        """The world's query problem for :attr:`policy` (built on first use; its terms follow the refits)."""
        if self._problem is None:
            self._problem = self.world.query_problem(self.policy, **self._planner_args[0])
        return self._problem

    @property
    def planner(self) -> QueryPlanner:
        """The query planner of :attr:`problem` (built on first use: the NLP build is the slow part of a
        learner, and refitting, the monitor and strategies that do not read its result do not need it)."""
        if self._planner is None:
            _, sizes, planner_options = self._planner_args
            problem = self.strategy.planning_problem(self.problem)
            opts = planner_kwargs(self.world.defaults)
            opts.update(sizes | {"seed": self.seed, "feasibility": problem.feasibility})
            opts.update(planner_options)
            self._planner = QueryPlanner(problem.terms, problem.constraints, problem.low, problem.high, **opts)
        return self._planner

    def _data(self) -> tuple[np.ndarray, np.ndarray]:
        """The demonstrations as the policy learns them (the world's ``to_policy_space``)."""
        demos = [self.world.to_policy_space(d) for d in self.demonstrations]
        return np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])

    def _fit(self) -> None:
        """Refit the BGMM, the planning model's calibration (when it has one) and the executed policy's tracker.

        ``stabilizer="auto"``: of the trackers of :func:`~planner.kinds.stabilizer_candidates`, the one
        :func:`~planner.kinds.auto_stabilizer` chooses: the best predicted success from the monitor's
        region-prior starts, ties broken by the reproduction of the demonstrations. The choice sees
        neither the held-out starts nor the simulator; without a planning model ``auto`` is ``calibrated``.
        With :attr:`fit_seeds` ``> 1`` (and a model): :func:`planner.refit.refit`, the fit of the BGMM
        seeds :func:`~planner.refit.fit_random_states` whose executed policy the monitor predicts best;
        with :attr:`fit_warm` also the fit warm-started from the last kept one.
        """
        states, actions = self._data()
        if self.model is not None:  # what the planning model identifies from the demonstrations (its docstring)
            self.model = self.model.calibrated(self.demonstrations)
        self._references = None  # the demonstrations the fidelity monitor compares with, in the policy's space
        auto = self.stabilizer == "auto" and self.model is not None
        self.goal_ball = self.world.goal_ball(states, actions)  # the final approach (docs/math.md §8)

        def choose_tracker(policy):
            return executed_tracker(self.stabilizer, self._base_tracker, self.world.defaults, states, actions,
                                    (policy, self._monitor_success, self._reproduction_of, len(self.monitor),
                                     self.goal_ball) if auto else None, policy)

        warm = self.warm_start(states, actions)
        kept = refit(self.policy, fit_random_states(self.seed, self.fit_seeds if self.model is not None else 1),
                     states, actions, choose_tracker, self._monitor_success, previous=warm, goal_ball=self.goal_ball)
        self._keep_fit(warm, states, actions)
        self.stabilizer_used, self.tracker = kept.stabilizer, kept.tracker
        self._monitor_rate = kept.monitor  # the monitors of this fit (None: computed on first use)
        self._reproduction = kept.reproduction

    @property
    def poe(self) -> ProductOfExperts:
        return ProductOfExperts(self.policy, self.tracker, goal_ball=self.goal_ball)

    def marginal_entropy(self) -> float:
        return float(renyi2(self.policy.state_marginal_.moment_matched()))

    def plan(self, starts: np.ndarray | None = None) -> QueryResult:
        """Fit ``q`` (warm-started from the last round's) and run the multi-start (also from ``starts``);
        appended to :attr:`results`."""
        init = self.results[-1].q if self.results else self.warm_q
        res = self.planner.plan(n_queries=self.n_queries, init_q=init, round_index=self.rounds_before + len(self.results),
                                starts=starts)
        self.results.append(res)
        return res

    def propose(self, k: int) -> tuple[QueryResult | None, StrategyResult]:
        """Plan (when the strategy or the ``H2(q)`` monitor needs it) and ask the strategy for ``k`` ranked queries.

        A strategy that ``needs_planner`` plans itself (:attr:`QueryContext.plan`); its round's result is the
        plan it ran."""
        if self.strategy.needs_planner:
            planned = len(self.results)
            sres = self.strategy.query(self.context(None, planner=True), k=k)
            res = self.results[-1] if len(self.results) > planned else None
        else:
            res = self.plan() if (self.monitor_q or self.strategy.needs_result) else None
            sres = self.strategy.query(self.context(res), k=k)
        self.strategy_results.append(sres)
        return res, sres

    def add_demonstrations(self, demonstrations: list) -> None:
        """Append demonstrations given from outside (a person's, read from files) and refit."""
        self.demonstrations.extend(demonstrations)
        self._fit()

    def _random_starts(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` of the world's random starts from ``rng`` (its ``random_starts`` on :attr:`n_jobs`
        processes, the same starts as ``random_start`` one by one)."""
        return np.asarray(self.world.random_starts(rng, n, self.n_jobs), dtype=float)

    def context(self, result: QueryResult | None, planner: bool = False) -> QueryContext:
        """What the strategy sees this round (no held-out starts, no simulator, no teacher); with ``planner``
        also :attr:`planner` and :meth:`plan`."""
        return QueryContext(
            policy=self.policy,
            rollout_policy=self.poe,
            low=np.asarray(self.problem.low, dtype=float),
            high=np.asarray(self.problem.high, dtype=float),
            sample=lambda n: self._random_starts(self.rng, int(n)),
            result=result,
            model=self.model,
            demonstrated=self._data()[0],
            monitor=tuple(self.monitor_trace),
            planner=self.planner if planner else None,
            plan=self.plan if planner else None,
        )

    def _demonstrate(self, options: np.ndarray, notes: list, keep: bool = True) -> list[np.ndarray]:
        """Ask the teacher from each ranked option until ``batch`` are served.

        Every query the teacher cannot serve is noted with the reason. With
        ``keep=False`` the demonstration only validates the first query (the last round).
        """
        served: list[np.ndarray] = []
        want = self.batch if keep else 1
        for x in options:
            x = np.array(x, dtype=float)
            try:
                demo = self.world.demonstrate(x)
            except ActiveBGMMError as exc:
                notes.append({"query": x.tolist(), "rejected": str(exc)})
                continue
            served.append(x)
            if keep:
                self.demonstrations.append(demo)
                self.demonstrated_from.append(x)
            if len(served) == want:
                break
        return served

    def round(self, iteration: int, demonstrate: bool, carried_seconds: float = 0.0, until: bool = False) -> RoundRecord:
        """Plan and evaluate the current model; optionally get the next demonstrations.

        With ``until=True`` a round whose stopping rule holds only validates its query.
        """
        t0 = time.perf_counter()
        n_fit = len(self.demonstrations)
        notes: list = []
        rate = float(self.evaluate(self.poe))
        monitor = self.observe_monitor()
        stop = self.would_stop(monitor)
        error = self.reproduction_error()  # of this fit, before the round's demonstrations are appended
        demonstrate = demonstrate and not (until and stop)
        res, sres = self.propose(self.batch)
        served = self._demonstrate(sres.queries, notes, keep=demonstrate)
        x = served[0] if served else None
        rec = RoundRecord(
            iteration=iteration,
            n_demos=n_fit,
            query=None if x is None else x.tolist(),
            q_entropy=None if res is None else res.q_entropy,
            marginal_entropy=self.marginal_entropy(),
            success_rate=rate,
            seconds=carried_seconds + time.perf_counter() - t0,
            strategy=self.strategy.name,
            # a start that is no multi-start candidate: evaluate the target there (when this round planned)
            log_target=None if x is None or res is None else float(self.planner.target.evaluate(x[None])[0]),
            n_components=int(self.policy.predictive_.n_components),
            queries=[s.tolist() for s in served],
            predicted_success=monitor,
            would_stop=stop,
            strategy_info=dict(sres.info),
            notes=notes,
            stabilizer=self.stabilizer_used,
            reproduction_error=error,
        )
        return rec

    def run(self, iterations: int, on_round: Callable[[RoundRecord], None] | None = None, progress: bool = False,
            until: bool = False) -> list[RoundRecord]:
        """``iterations`` rounds of demonstration and refit; ``iterations + 1`` records.

        Record ``k`` describes the model fitted on the initial demonstrations
        plus ``k`` rounds of queried ones, and the query it asks for next. With
        ``until=True`` the loop also ends at the first round whose stopping rule holds.
        A learner that already holds records (a resumed run: :attr:`history` restored,
        its demonstrations given) continues at record ``len(history)``.
        """
        if iterations < 0:
            raise InvalidInputError(f"iterations must be >= 0, got {iterations}")
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=iterations + 1, desc=f"{self.strategy.name} seed {self.seed}", unit="round", leave=False)
        carried = 0.0
        first = len(self.history)
        if bar is not None:
            bar.update(min(first, iterations + 1))
        for it in range(first, iterations + 1):
            rec = self.round(it, demonstrate=it < iterations, carried_seconds=carried, until=until)
            self.history.append(rec)
            if on_round is not None:
                on_round(rec)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{rec.success_rate:.2f}",
                                H2q="-" if rec.q_entropy is None else f"{rec.q_entropy:.2f}")
            if it == iterations or (until and rec.would_stop):
                break
            t0 = time.perf_counter()
            self._fit()
            carried = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        return self.history

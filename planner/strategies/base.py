"""What a query strategy is given, what it returns, and the interface every strategy implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from models.errors import InvalidInputError
from planner.planning_model import PlanningModel

__all__ = ["PlanningModel", "QueryContext", "StrategyResult", "QueryStrategy"]


@dataclass(frozen=True)
class QueryContext:
    """Everything a strategy may use in one round.

    Attributes:
        policy: the fitted :class:`~models.bgmm.BGMMPolicy`.
        rollout_policy: the policy the robot executes (the product of experts).
        low, high: ``(D,)`` the query region.
        sample: ``n -> (n, D)`` feasible starts drawn from the region prior.
        result: this round's :class:`~planner.query.QueryResult` (the paper's
            query problem, solved), or ``None``.
        model: the task's :class:`PlanningModel`, or ``None`` when the task has none.
        demonstrated: ``(M, D)`` every state demonstrated so far.
        monitor: the loop's monitor (predicted success from its fixed region-prior
            starts, by the planning model) of every round's fit so far, oldest first;
            the last is this round's (empty without a planning model or before a round).
        planner: for a strategy that ``needs_planner``, the :class:`~planner.query.QueryPlanner` built on
            its :meth:`QueryStrategy.planning_problem` (its terms are the strategy's to set), else ``None``.
        plan: with :attr:`planner`, ``starts (S, D) or None -> QueryResult``: the q fit and the multistart
            of this round (from q's components, the planner's extra starts and ``starts``), recorded by the loop.
    """

    policy: Any
    rollout_policy: Any
    low: np.ndarray
    high: np.ndarray
    sample: Callable[[int], np.ndarray]
    result: Any = None
    model: PlanningModel | None = None
    demonstrated: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    monitor: tuple[float, ...] = ()
    planner: Any = None
    plan: Callable[[np.ndarray | None], Any] | None = None

    def scaled(self, Y: np.ndarray) -> np.ndarray:
        """``(Y - low) / (high - low)``: starts in units of the region's extent (the rollout strategies' distances)."""
        return (np.asarray(Y, dtype=float) - self.low) / (np.asarray(self.high, dtype=float) - np.asarray(self.low, dtype=float))

    def demonstrated_starts(self, dim: int) -> np.ndarray:
        """:attr:`demonstrated` where it lives in the starts' space (``dim`` columns), else ``(0, dim)``: a
        task-space policy's states are not the joint configurations the Panda's starts are."""
        d = np.asarray(self.demonstrated, dtype=float)
        return d if d.ndim == 2 and d.shape[1] == dim else np.zeros((0, dim))


@dataclass(frozen=True)
class StrategyResult:
    """Ranked queries of one round (best first) and what the strategy measured.

    Attributes:
        queries: ``(n, D)`` starts, best first (``n >= k`` where possible: the
            ones after the first ``k`` are fallbacks when the teacher cannot serve one).
        scores: ``(n,)`` the strategy's score of each query (higher is better).
        info: small JSON-serialisable measurements (e.g. ``predicted_success``).
    """

    queries: np.ndarray
    scores: np.ndarray
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = np.array(self.queries, dtype=float, copy=True)
        s = np.array(self.scores, dtype=float, copy=True)
        if q.ndim != 2 or s.shape != (len(q),):
            raise InvalidInputError(f"queries must be (n, D) with (n,) scores, got {q.shape} and {s.shape}")
        q.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "queries", q)
        object.__setattr__(self, "scores", s)


class QueryStrategy(ABC):
    """Chooses where the next demonstrations should start.

    A strategy sees the fitted policy, the task's query problem (solved, in
    :attr:`QueryContext.result`) and the task's planning model: never the
    held-out starts, the simulator's outcomes or the teacher.
    """

    #: The name it is selected by (``--strategy NAME``).
    name: ClassVar[str]
    #: Whether it needs :attr:`QueryContext.model`.
    needs_model: ClassVar[bool] = False
    #: Whether it needs :attr:`QueryContext.result` (the q fit and multi-start).
    needs_result: ClassVar[bool] = False
    #: Whether it runs the planner itself (:attr:`QueryContext.planner` and :attr:`QueryContext.plan`),
    #: built on :meth:`planning_problem`.
    needs_planner: ClassVar[bool] = False

    def planning_problem(self, problem):
        """The :class:`~planner.problems.Problem` this strategy's planner is built on, from the task's
        ``problem`` (the paper's query problem). Default: ``problem`` itself."""
        return problem

    @abstractmethod
    def query(self, context: QueryContext, k: int = 1) -> StrategyResult:
        """At least ``k`` ranked feasible queries (fewer only if no more exist)."""

    def _check(self, context: QueryContext, k: int) -> None:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InvalidInputError(f"k (queries per round) must be an integer >= 1, got {k!r}")
        if self.needs_model and context.model is None:
            raise InvalidInputError(f"strategy {self.name!r} needs the task's planning model, and this task has none")
        if self.needs_result and context.result is None:
            raise InvalidInputError(f"strategy {self.name!r} needs the solved query problem (context.result)")
        if self.needs_planner and (context.planner is None or context.plan is None):
            raise InvalidInputError(f"strategy {self.name!r} needs its query planner (context.planner and context.plan)")

"""What the active-learning loop needs from a task (:class:`World`) and what it records per round (:class:`RoundRecord`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable, Mapping

import numpy as np

from models.bgmm import BGMMPolicy
from models.poe import LinearTracker

from .planning_model import PlanningModel
from .problems import Problem

__all__ = ["World", "PlanningModel", "RoundRecord"]


class World:
    """What the loop needs from a simulated task (e.g. ``robot.point2d.world.Point2DWorld``), and its
    optional capabilities with their defaults.

    A world subclasses this and implements the required methods (:meth:`query_problem`,
    :meth:`initial_starts`, :meth:`demonstrate`, :meth:`random_start`, :meth:`stabilizer`,
    :meth:`success_rate`); it overrides an optional one where it has the capability.

    Attributes:
        task: the task description.
        defaults: the task kind's settings: ``n_components`` (BGMM),
            ``q_components``, ``n_draws``, ``qfit_max_iter``, ``extra_starts`` and
            ``solver_options`` (the planner's, see :func:`planner.problems.planner_kwargs`); optional
            ``tracker_anchor`` and ``tracker_axes``, the calibrated tracker's fit (:func:`kind_tracker`).
        planning_model: optional: a method ``() -> PlanningModel``, the task's own model of a rollout
            (:class:`~planner.planning_model.PlanningModel`) for rollout-aware strategies and the
            monitors; ``None`` (the default): the world has none. Read on the class too (a world
            kind's default strategy depends on it), so it is not a method returning ``None``.
        units: optional: the length unit the world works in (``robot.units.LengthUnit``: states and
            actions are the task file's divided by it; the loop never converts, its callers do).
    """

    task: object
    defaults: Mapping
    planning_model: Callable[[], PlanningModel] | None = None

    @classmethod
    def defaults_for(cls, task) -> Mapping:
        """The :attr:`defaults` a world of this kind has on ``task``, without building it (a kind whose
        settings depend on the task, e.g. on its policy space, overrides this)."""
        return cls.defaults

    def query_problem(self, policy: BGMMPolicy, **options) -> Problem:
        """The task's query problem for ``policy`` (``options``: e.g. ``beta``)."""
        raise NotImplementedError

    def initial_starts(self) -> np.ndarray:
        """``(n, D)`` the starts of the first demonstrations."""
        raise NotImplementedError

    def demonstrate(self, start):
        """A demonstration from ``start``, in the robot's own coordinates."""
        raise NotImplementedError

    def random_start(self, rng: np.random.Generator) -> np.ndarray:
        """``(D,)`` one start drawn from ``rng``."""
        raise NotImplementedError

    def stabilizer(self) -> LinearTracker:
        """The tracker the executed policy multiplies in (its fixed covariance)."""
        raise NotImplementedError

    def success_rate(self, policy) -> float:
        """The fraction of the held-out starts from which ``policy`` succeeds in the simulated world."""
        raise NotImplementedError

    # ------------------------------------------------------------------ optional capabilities

    def to_policy_space(self, demonstration):
        """The demonstration in the coordinates the policy learns in (e.g. the Panda's cup pose).
        Default: the demonstration itself."""
        return demonstration

    def goal_ball(self, states, actions):
        """The executed policy's :class:`~models.goal_ball.GoalBall` fitted to the demonstrated ``states`` and
        ``actions`` in the policy's space, or ``None`` (the default: no final-approach constraint)."""
        return None

    def random_starts(self, rng: np.random.Generator, n: int, n_jobs: int = 1) -> np.ndarray:
        """``(n, D)``: ``n`` of :meth:`random_start`'s draws at once, the same starts and the same ``rng``
        state after (a world may compute them on ``n_jobs`` processes). Default: one by one."""
        return np.array([self.random_start(rng) for _ in range(n)])


@dataclass(frozen=True)
class RoundRecord:
    """One row of ``history.json``.

    Attributes:
        iteration: 0 for the initial model, then one per round of new demonstrations.
        n_demos: demonstrations the policy of this round was fitted on.
        query: the (first) start the teacher demonstrates from next (``None`` when
            no feasible query was found; in the last round, the validated next query).
        q_entropy: ``H2(q)`` of this round's target approximation.
        marginal_entropy: ``H2`` of the moment-matched BGMM marginal ``p(x)``.
        success_rate: PoE-policy rollouts from the held-out starts.
        seconds: wall time of the round (planning, evaluation, and the
            demonstration and refit that led to it).
        strategy: the strategy's name.
        log_target: the information density ``log p̃`` at ``query`` (``None`` when the round did not plan).
        n_components: BGMM components kept after pruning.
        queries: every start demonstrated this round (``batch`` of them).
        predicted_success: the monitor: the fraction of the fixed region-prior
            starts from which the planning model predicts the policy succeeds
            (``None`` without a planning model).
        would_stop: the stopping rule: ``predicted_success >= stop_at`` and ``reproduction_error <=
            max_reproduction_error``.
        strategy_info: what the strategy measured (e.g. its fallback).
        notes: queries the teacher could not serve, with the reason.
        stabilizer: the tracker covariance of this round's executed policy
            (``"calibrated"``, ``"goal-anchored"`` or ``"fixed"``; with ``stabilizer="auto"`` the one chosen).
        reproduction_error: the fidelity monitor: the mean distance of the planning model's rollouts
            of the executed policy from the demonstrations' starts to the demonstrations
            (:func:`planner.fidelity.reproduction_errors`, in the world's units; ``None`` without a model).
    """

    iteration: int
    n_demos: int
    query: list | None
    q_entropy: float | None
    marginal_entropy: float
    success_rate: float
    seconds: float
    strategy: str
    log_target: float | None = None
    n_components: int = 0
    queries: list = field(default_factory=list)
    predicted_success: float | None = None
    would_stop: bool = False
    strategy_info: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    stabilizer: str = ""
    reproduction_error: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

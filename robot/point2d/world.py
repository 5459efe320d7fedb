"""The 2D task as seen by the active-learning loop: teacher, query problem, held-out evaluation, random starts."""

from __future__ import annotations

import numpy as np

from models.goal_ball import GoalBall
from models.poe import LinearTracker
from planner.problems import Problem
from planner.world import World
from robot.demonstration import Demonstration
from robot.point2d.held_out import held_out_starts
from robot.point2d.planning_model import PointPlanningModel
from robot.point2d.problem import DEFAULTS, point2d_problem
from robot.point2d.rollout import rollout, success_rate
from robot.point2d.teacher import PointTeacher
from robot.point2d.task import Point2DTask
from robot.units import LengthUnit

__all__ = ["Point2DWorld"]


class Point2DWorld(World):
    """Everything the loop needs from the simulated 2D world (a :class:`planner.world.World`).

    The world works on the task divided by its length unit (:attr:`Point2DTask.length_unit`,
    docs/math.md "Units"): every state, action, query and demonstration it takes or gives is in
    those units; :attr:`units` converts to and from the task file's.

    Args:
        task: the task, in its file's units.
        seed: seeds the teacher's velocity noise.

    Attributes:
        defaults: the kind's BGMM and planner settings (:data:`robot.point2d.problem.DEFAULTS`).
        units: the task's length unit.
        task: the task in the world's units (``file_task.scaled(1 / ℓ)``; the same task when ``ℓ = 1``).
        file_task: the task as given.
    """

    defaults = DEFAULTS

    def __init__(self, task: Point2DTask, seed: int = 0):
        self.file_task = task
        self.units = LengthUnit(task.length_unit)
        self.task = task if self.units.length == 1.0 else task.scaled(1.0 / self.units.length)
        self.teacher = PointTeacher(self.task, seed=seed)

    @property
    def dim(self) -> int:
        return 2

    def initial_starts(self) -> np.ndarray:
        return self.task.simulation_starts()

    def query_problem(self, policy, **options) -> Problem:
        """The task's query problem for ``policy`` (:func:`robot.point2d.problem.point2d_problem`; options: ``beta``)."""
        return point2d_problem(self.task, policy, **options)

    def planning_model(self) -> PointPlanningModel:
        """The planner's own model of a rollout (point dynamics and rectangles; no MuJoCo)."""
        return PointPlanningModel(self.task)

    def held_out_starts(self) -> np.ndarray:
        return held_out_starts(self.task)

    def demonstrate(self, start) -> Demonstration:
        return self.teacher.demonstrate(np.asarray(start, dtype=float))

    def random_start(self, rng: np.random.Generator) -> np.ndarray:
        """A uniformly random feasible start (the paper's random baseline)."""
        return self.task.sample_free(1, rng)[0]

    def stabilizer(self) -> LinearTracker:
        """The LQR tracker toward the goal (``x_{t+1} = x_t + dt u``)."""
        return LinearTracker(self.task.goal_position, self.task.dt)

    def goal_ball(self, states, actions) -> GoalBall | None:
        """The ball round the goal in which the executed policy must approach it, from the demonstrations
        (:meth:`models.goal_ball.GoalBall.fit` with the goal tolerance; docs/math.md §8)."""
        return GoalBall.fit(self.task.goal_position, states, actions, self.task.goal_tolerance)

    def success_rate(self, policy, starts=None) -> float:
        """Fraction of successful mean-action rollouts of ``policy`` from the held-out starts."""
        starts = self.held_out_starts() if starts is None else starts
        return success_rate(self.task, policy, starts, mode="mean")

    def rollout(self, policy, start, **kw):
        return rollout(self.task, policy, start, **kw)

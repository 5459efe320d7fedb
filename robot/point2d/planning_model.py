r"""The planner's own model of the 2D task: the point's dynamics and the rectangles, no simulator.

A query strategy may predict what the current policy does from a start, but
not ask MuJoCo or the teacher. This model integrates the same point as
:mod:`robot.point2d.scene` in closed form, for a whole batch of starts at
once: the velocity actuator :math:`f = k_v (u - \dot q)` on a mass :math:`m`,
stepped by MuJoCo's implicit-in-velocity integrator with the scene's substep
:math:`h`, is

.. math::
    v_{k+1} = \frac{v_k + \alpha u}{1 + \alpha}, \qquad
    q_{k+1} = q_k + h\, v_{k+1}, \qquad \alpha = h k_v / m,

and a contact is a substep position (or the period's end) whose exact
clearance to an obstacle is below the point's radius. The stopping rules are
those of :func:`robot.point2d.rollout.rollout` (goal reached at the start of a
period; collision; left the region at the end of a period; non-finite command;
timeout), so the verdicts agree with a MuJoCo rollout (``tests/robot/point2d/test_planning_model.py``
pins the agreement rate).
"""

from __future__ import annotations

import math

import numpy as np

from models.errors import InvalidInputError
from planner.planning_model import PlanningModel
from robot.demonstration import Outcomes, RolloutBatch
from robot.point2d.scene import MAX_TIMESTEP, POINT_RADIUS, actuation_noise
from robot.point2d.task import Point2DTask

__all__ = ["VERDICTS", "Outcomes", "PointPlanningModel"]

#: Verdict codes of :attr:`Outcomes.verdicts`, in the order of their codes (0 = success).
VERDICTS = ("success", "collision", "left region", "timeout", "invalid action")


class PointPlanningModel(PlanningModel):
    """Batched closed-form rollouts of a policy on a :class:`Point2DTask`.

    The dynamics are the task's nominal ones (``[dynamics]``: the servo rate ``k_v / m``; no gain, no
    noise), never the simulator's: a task whose ``[simulator]`` differs is a world the model does not
    know. :meth:`of_simulator` is the model of that world itself (an evaluator, not for strategies).

    Args:
        task: the task (its region, goal, rectangles, ``dt``, rollout limits and nominal dynamics).
        servo_rate: the servo rate to model (default: the task's nominal ``dynamics.servo_rate``).
        actuator_gain: the realised fraction of each (clipped) command (default 1).
        actuation_noise: whether the realised commands carry the ``[simulator]``'s actuation noise
            (the same sequence per start as MuJoCo's, :func:`robot.point2d.scene.actuation_noise`).
    """

    def __init__(self, task: Point2DTask, *, servo_rate: float | None = None, actuator_gain: float = 1.0,
                 actuation_noise: bool = False):
        if not isinstance(task, Point2DTask):
            raise InvalidInputError(f"PointPlanningModel needs a Point2DTask, got {type(task).__name__}")
        rate = task.dynamics.servo_rate if servo_rate is None else float(servo_rate)
        if not (math.isfinite(rate) and rate > 0 and math.isfinite(actuator_gain) and actuator_gain > 0):
            raise InvalidInputError(f"servo_rate and actuator_gain must be finite and > 0, got {rate}, {actuator_gain}")
        self.noisy = bool(actuation_noise) and task.simulator.actuation_noise > 0
        self.task = task
        self.n_substeps = max(1, math.ceil(task.dt / MAX_TIMESTEP - 1e-9))
        self.substep = task.dt / self.n_substeps
        self.alpha = self.substep * rate
        self.actuator_gain = float(actuator_gain)

    @classmethod
    def of_simulator(cls, task: Point2DTask) -> PointPlanningModel:
        """The model of the simulated world, with ``[simulator]``'s servo rate, actuator gain and actuation
        noise (what a mismatched evaluator judges by; a strategy must use the nominal model)."""
        return cls(task, servo_rate=task.simulated_servo_rate, actuator_gain=task.simulator.actuator_gain,
                   actuation_noise=True)

    @property
    def low(self) -> np.ndarray:
        return self.task.low

    @property
    def high(self) -> np.ndarray:
        return self.task.high

    def sample_starts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` starts uniform on the query region's feasible set (the region prior ``p_sim``)."""
        return self.task.sample_free(int(n), rng, self.task.query_margin)

    def _contact(self, x: np.ndarray) -> np.ndarray:
        """Whether each point's sphere penetrates a rectangle (the task's exact clearance)."""
        if not self.task.obstacles:
            return np.zeros(len(x), dtype=bool)
        return self.task.clearance(x) < POINT_RADIUS

    def simulate(self, policy, starts, *, record: bool = False, max_time: float | None = None) -> Outcomes:
        """Roll ``policy.predict`` out from every row of ``starts`` at once.

        Args:
            policy: maps ``(N, 2)`` states to ``(N, 2)`` mean commands.
            starts: ``(N, 2)`` starts.
            record: keep every start's visited states (``Outcomes.paths``).
            max_time: time limit (default ``task.rollout.max_time``).

        Raises:
            InvalidInputError: ``starts`` is not a finite ``(N, 2)`` array, or
                the policy returns the wrong shape.
        """
        task = self.task
        max_time = task.rollout.max_time if max_time is None else max_time
        batch = RolloutBatch(starts, 2, VERDICTS, max_time, task.dt)
        X, h, a = batch.states, self.substep, self.alpha
        V = np.zeros_like(X)
        W = (np.stack([actuation_noise(task, s, batch.n_steps) for s in batch.starts], axis=1) if self.noisy
             else None)  # (n_steps, N, 2)
        # Visited states by step: a start runs from step 0 until it stops, so its path is
        # the first steps + 1 rows of its column.
        trail = np.full((batch.n_steps + 1,) + X.shape, np.nan) if record else None
        if record:
            trail[0] = X
        goal, tol, lim = task.goal_position, task.goal_tolerance, task.rollout.max_speed
        lo, hi = task.low, task.high
        for _ in range(batch.n_steps):
            idx = batch.running()
            idx = batch.stop(idx, np.linalg.norm(X[idx] - goal, axis=1) <= tol, "success")
            if len(idx) == 0:
                break
            idx, U = batch.commands(policy, idx, 2, "policy.predict")
            U = np.clip(U, -lim, lim)
            if self.actuator_gain != 1.0 or W is not None:  # what the actuators realise, within their range
                U = self.actuator_gain * U + (0.0 if W is None else W[batch.steps[idx], idx])
                U = np.clip(U, -lim, lim)  # as MuJoCo clips ctrl
            x, v = X[idx], V[idx]
            contact = np.zeros(len(idx), dtype=bool)
            for _ in range(self.n_substeps):
                contact |= self._contact(x)  # MuJoCo detects contacts at the pre-step state
                v = (v + a * U) / (1.0 + a)
                x = x + h * v
            contact |= self._contact(x)
            X[idx], V[idx] = x, v
            batch.steps[idx] += 1
            if record:
                trail[batch.steps[idx], idx] = x
            rest = batch.stop(idx, contact, "collision")
            batch.stop(rest, ~np.all((X[rest] >= lo) & (X[rest] <= hi), axis=1), "left region")
        idx = batch.running()
        batch.stop(idx, np.linalg.norm(X[idx] - goal, axis=1) <= tol, "success")
        paths = tuple(trail[: batch.steps[i] + 1, i].copy() for i in range(len(X))) if record else None
        return batch.outcomes(paths=paths)

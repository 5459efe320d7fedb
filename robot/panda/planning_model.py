r"""The planner's own model of the Panda task: a kinematic rollout against the FCL world, no MuJoCo.

A query strategy may predict what the current policy does from a start, but
not ask MuJoCo or the teacher. The arm's joint servos are given the target
``clip(q + dt·u, limits)`` every period (:mod:`robot.panda.rollout`) and
reach only part of it within the period; the model moves by the same part,
the servo gain ``α``:

.. math::
    q_{k+1} = \operatorname{clip}\big(q_k + \alpha\, dt\,\operatorname{clip}(u_k, -\dot q_{\max}, \dot q_{\max}),\;
              q_{\min}, q_{\max}\big), \qquad u_k = \pi(q_k),

with ``π`` the executed joint-velocity policy (the learned policy itself in
joint space, or it through the IK layer in task space:
``PandaWorld.executable``), evaluated on the whole batch of still-running
starts at once. The stopping rules and their order are those of
:func:`robot.panda.rollout.rollout`: at the start of a period the cup centre
within ``tolerances.position`` of the target (success); then a non-finite
command (``"invalid action"``); then the step; then a contact at the state
reached (some FCL pair of the task's :class:`~robot.panda.collision.CollisionWorld`
penetrating, :class:`~robot.panda.batch_collision.BatchCollisionCheck`:
``"collision"``); then the cup tilted beyond ``tolerances.tilt``
(``"tilted"``); ``"timeout"`` after ``max_time``. The cup pose and the tilt
come from the same batched forward kinematics as the contacts.

``α`` is identified from the demonstrations the learner holds (:meth:`ArmPlanningModel.calibrated`:
the least-squares ratio of each period's realised joint displacement to its commanded one),
so the model knows the robot only through data it was given. On the simulated Panda the
servos reach about two thirds of each commanded step, so a learned policy's rollout takes
longer than the kinematic ``α = 1`` predicts, which is the difference between reaching the
target and a timeout for slow policies (the verdicts' agreement with MuJoCo:
``tests/robot/panda/test_panda_planning_model.py``).

What it leaves out: the servos' lag beyond ``α`` (a first-order response) and MuJoCo's contacts during a period
(it checks the state at the period's end), and MuJoCo's geometry (a convex
hull per mesh, where FCL has one per link: the model is the more cautious).
``tests/robot/panda/test_panda_planning_model.py`` pins the agreement with MuJoCo's verdicts.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Callable

import numpy as np

from models.errors import InvalidInputError
from planner.parallel import check_jobs
from planner.planning_model import PlanningModel
from robot.demonstration import Outcomes, RolloutBatch, SplitRollouts

from .batch_collision import BatchCollisionCheck
from .collision import CollisionWorld
from .kinematics import tilt
from .rollout import REASONS

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["VERDICTS", "ArmPlanningModel"]

#: Verdict codes of :attr:`Outcomes.verdicts` (0 = success, then the MuJoCo rollout's reasons).
VERDICTS = ("success", *REASONS)


class ArmPlanningModel(SplitRollouts, PlanningModel):
    """Batched kinematic rollouts of a policy on a :class:`~robot.panda.task.PandaTask`.

    Args:
        task: the task (target, tolerances, ``dt``, ``max_time``).
        collision: the task's collision world.
        executable: maps a policy in the policy's space to the joint-velocity
            policy the arm executes (default: the policy itself, joint space).
        state: maps ``(n, 7)`` configurations to the policy's states, for
            :attr:`Outcomes.paths` (default: the configurations, joint space).
        gain: the servo gain ``α`` (the module docstring), in ``(0, 2]``; 1 is the kinematic model.
        n_jobs: processes :meth:`simulate` splits its starts over
            (:class:`~robot.demonstration.SplitRollouts`: the same outcomes, to rounding).
    """

    def __init__(self, task: PandaTask, collision: CollisionWorld, *,
                 executable: Callable | None = None, state: Callable[[np.ndarray], np.ndarray] | None = None,
                 gain: float = 1.0, n_jobs: int = 1):
        if not isinstance(collision, CollisionWorld):
            raise InvalidInputError(f"ArmPlanningModel needs a CollisionWorld, got {type(collision).__name__}")
        gain = float(gain)
        if not (np.isfinite(gain) and 0 < gain <= 2):
            raise InvalidInputError(f"gain must be in (0, 2], got {gain!r}")
        self.gain = gain
        self.n_jobs = check_jobs(n_jobs)
        self.task = task
        self.check = BatchCollisionCheck(collision)
        self._cup = self.check.poses.cup
        self.executable = executable
        self.state = state
        panda = collision.panda
        self.lower, self.upper = np.asarray(panda.lower, float), np.asarray(panda.upper, float)
        self.max_speed = np.asarray(panda.velocity_limit, float)
        self.nq = int(panda.nq)

    def servo_gain(self, demonstrations) -> float | None:
        r"""``α``: the least-squares ratio of realised to commanded joint displacement in ``demonstrations``.

        .. math::
            \alpha = \frac{\sum_t \langle q_{t+1} - q_t,\; dt\,\bar u_t \rangle}{\sum_t \lVert dt\,\bar u_t \rVert^2},
            \qquad \bar u_t = \operatorname{clip}(u_t, -\dot q_{\max}, \dot q_{\max}),

        over every period of every demonstration (``states (T, 7)`` the configurations the
        commands ``actions (T, 7)`` were applied at) whose target ``q_t + dt ū_t`` lies within
        the joint limits. ``None`` when no period commands any motion.
        """
        dt, lower, upper, max_speed = self.task.dt, self.lower, self.upper, self.max_speed
        num = den = 0.0
        for demo in demonstrations:
            Q, U = np.asarray(demo.states, dtype=float), np.asarray(demo.actions, dtype=float)
            if Q.ndim != 2 or len(Q) < 2:
                continue
            step = dt * np.minimum(np.maximum(U[:-1], -max_speed), max_speed)
            inside = np.all((Q[:-1] + step >= lower) & (Q[:-1] + step <= upper), axis=1)
            num += float(np.sum((Q[1:] - Q[:-1])[inside] * step[inside]))
            den += float(np.sum(step[inside] ** 2))
        return num / den if den > 0 else None

    def calibrated(self, demonstrations) -> ArmPlanningModel:
        """This model with the servo gain identified from ``demonstrations`` (joint space, :meth:`servo_gain`);
        this model itself when they command no motion.

        Raises:
            InvalidInputError: the identified gain is outside ``(0, 2]`` (the demonstrations do not move
                the way they command, e.g. states and actions of different robots).
        """
        gain = self.servo_gain(demonstrations)
        if gain is None or gain == self.gain:
            return self
        if not (0 < gain <= 2):
            raise InvalidInputError(
                f"the demonstrations realise {gain:.3g} of their commanded joint displacement (expected in (0, 2]): "
                "are their states and actions from the same arm and control period?")
        model = copy.copy(self)
        model.gain = float(gain)
        return model


    def _cup_error(self, p: np.ndarray) -> np.ndarray:
        """``(n,)`` distance of the cup centre to the target, from body positions ``p (n, B, 3)``."""
        return np.linalg.norm(p[:, self._cup] - self.task.target.position, axis=1)

    def simulate(self, policy, starts, *, record: bool = False, max_time: float | None = None) -> Outcomes:
        """Roll ``policy`` out from every row of ``starts`` at once (the module docstring's model).

        Args:
            policy: the policy in the world's policy space (``predict`` on a batch).
            starts: ``(N, 7)`` joint configurations (feasible starts: the model does not check them).
            record: keep every start's visited states (``paths``, in the policy's
                state) and configurations.
            max_time: time limit (default ``task.max_time``).

        Returns:
            :class:`~robot.demonstration.Outcomes` with codes into :data:`VERDICTS`.

        Raises:
            InvalidInputError: ``starts`` is not a finite ``(N, 7)`` array, ``max_time``
                is not finite and positive, or the executed policy returns the wrong shape.
        """
        return self._rollouts(policy, starts, record, max_time)

    def _simulate(self, policy, starts, record: bool, max_time: float | None) -> Outcomes:
        task, nq = self.task, self.nq
        batch = RolloutBatch(starts, nq, VERDICTS, task.max_time if max_time is None else max_time, task.dt)
        command = policy if self.executable is None else self.executable(policy)
        Q, cup = batch.states, self._cup
        tol_p, tol_tilt = task.tolerances.position, task.tolerances.tilt
        history = np.empty((batch.n_steps + 1, len(Q), nq)) if record else None
        if record:
            history[0] = Q
        error = self._cup_error(self.check.poses(Q)[1])
        for k in range(batch.n_steps):
            idx = batch.running()
            idx = batch.stop(idx, error[idx] <= tol_p, "success")
            if len(idx) == 0:
                break
            idx, U = batch.commands(command, idx, nq, "the executed policy")
            U = np.minimum(np.maximum(U, -self.max_speed), self.max_speed)
            Q[idx] = np.minimum(np.maximum(Q[idx] + (self.gain * task.dt) * U, self.lower), self.upper)
            batch.steps[idx] += 1
            if record:
                history[k + 1, idx] = Q[idx]
            R, p = self.check.poses(Q[idx])  # one batched FK for the contacts, the cup's error and tilt
            error[idx] = self._cup_error(p)
            contact, tilted = self.check.contact(R, p), tilt(R[:, cup]) > tol_tilt
            rest = batch.stop(idx, contact, "collision")
            batch.stop(rest, tilted[~contact], "tilted")
        idx = batch.running()
        batch.stop(idx, error[idx] <= tol_p, "success")
        if not record:
            return batch.outcomes()
        configurations = tuple(history[: s + 1, i].copy() for i, s in enumerate(batch.steps))
        paths = configurations
        if self.state is not None and len(Q):
            flat = np.asarray(self.state(np.concatenate(configurations)), dtype=float)
            paths = tuple(np.split(flat, np.cumsum(batch.steps + 1)[:-1]))
        return batch.outcomes(paths=paths, configurations=configurations)

"""Execute a policy in the MuJoCo scene of the 2D task."""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from models.errors import InfeasibleError, InvalidInputError
from robot.demonstration import Rollout
from robot.point2d.scene import POINT_RADIUS, actuation_noise, scene_for
from robot.point2d.task import Point2DTask

__all__ = ["Policy", "MODES", "REASONS", "rollout", "success_rate"]

#: How an action is drawn from the policy at each step.
MODES = ("mean", "sample")
#: Reasons of a failed rollout.
REASONS = ("collision", "timeout", "left region", "invalid action")


@runtime_checkable
class Policy(Protocol):
    """Anything mapping states ``(N, Dx)`` to velocity commands ``(N, Du)``."""

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Mean command ``E[u | x]`` for each row of ``X``."""
        ...

    def sample(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One command ``u ~ p(u | x)`` for each row of ``X``."""
        ...


def rollout(
    task: Point2DTask,
    policy: Policy,
    start: np.ndarray,
    *,
    mode: str = "mean",
    rng: np.random.Generator | None = None,
    max_time: float | None = None,
) -> Rollout:
    """Run ``policy`` as the velocity command of the point from ``start``.

    Every period ``dt`` the command is ``policy.predict(x[None])[0]``
    (``mode="mean"``) or ``policy.sample(x[None], rng)[0]`` (``mode="sample"``),
    clipped to the actuators' range ``|u_i| <= task.rollout.max_speed``, and
    applied for one period in MuJoCo (with the ``[simulator]`` gain and actuation noise,
    :func:`robot.point2d.scene.actuation_noise`). The rollout stops at the first of:

    - the goal is reached, ``||x - goal|| <= tolerance`` (success);
    - MuJoCo reports a contact between the point and an obstacle ("collision");
    - the point leaves the region ("left region");
    - the command is not finite ("invalid action");
    - ``max_time`` has elapsed ("timeout").

    Args:
        task: the task.
        policy: see :class:`Policy`.
        start: ``(2,)`` start, in the region and not in contact.
        mode: ``"mean"`` or ``"sample"``.
        rng: generator for ``mode="sample"`` (default: a fresh unseeded one).
        max_time: time limit in seconds (default ``task.rollout.max_time``).

    Returns:
        A :class:`Rollout` with ``states`` ``(T+1, 2)`` (first row the start)
        and ``actions`` ``(T, 2)``.

    Raises:
        InvalidInputError: bad ``mode``, ``start``, ``max_time`` or action shape.
        InfeasibleError: the start is outside the region or in contact.
    """
    if mode not in MODES:
        raise InvalidInputError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "sample" and rng is None:
        rng = np.random.default_rng()
    max_time = task.rollout.max_time if max_time is None else float(max_time)
    if not (math.isfinite(max_time) and max_time > 0):
        raise InvalidInputError(f"max_time must be finite and > 0, got {max_time!r}")
    x = np.asarray(start, dtype=float)
    if x.shape != (2,) or not np.all(np.isfinite(x)):
        raise InvalidInputError(f"start must be a finite (2,) point, got {start!r}")
    if not task.region.contains(x[None])[0]:
        raise InfeasibleError(f"rollout start {x.tolist()} is outside the region")
    if task.clearance(x) <= POINT_RADIUS:
        raise InfeasibleError(
            f"rollout start {x.tolist()} is in collision (clearance {task.clearance(x):.4g} "
            f"<= point radius {POINT_RADIUS})")

    scene = scene_for(task)
    limit = scene.ctrl_limit
    data = scene.make_data(x)
    x = data.qpos.copy()
    # scalar copies: this loop runs for every step of every evaluation rollout
    gx, gy, tol = task.goal[0], task.goal[1], task.goal_tolerance
    (lx, ly), (hx, hy) = task.region.low, task.region.high

    def reached(p: np.ndarray) -> bool:
        return math.hypot(p[0] - gx, p[1] - gy) <= tol

    states, actions = [x], []
    reason, collided = "timeout", False
    n_steps = math.ceil(max_time / task.dt - 1e-9)
    noise = actuation_noise(task, x, n_steps)
    for t in range(n_steps):
        if reached(x):
            reason = ""
            break
        X = x[None]
        raw = policy.predict(X) if mode == "mean" else policy.sample(X, rng)
        u = np.asarray(raw, dtype=float)
        if u.shape != (1, 2):
            raise InvalidInputError(
                f"policy.{'predict' if mode == 'mean' else 'sample'} must return (1, 2) "
                f"for one state, got {u.shape}")
        u = u[0]
        if not (math.isfinite(u[0]) and math.isfinite(u[1])):
            reason = "invalid action"
            break
        u = np.minimum(np.maximum(u, -limit), limit)
        x, contact = scene.step(data, u, None if noise is None else noise[t])
        states.append(x)
        actions.append(u)
        if contact:
            reason, collided = "collision", True
            break
        if not (lx <= x[0] <= hx and ly <= x[1] <= hy):
            reason = "left region"
            break
    else:
        if reached(x):
            reason = ""

    states_arr = np.array(states)
    reached = bool(task.reached(x))
    return Rollout(
        states=states_arr,
        actions=np.array(actions).reshape(-1, 2),
        success=reason == "",
        reached=reached,
        collided=collided,
        reason=reason,
        info={
            "mode": mode,
            "steps": len(actions),
            "time": len(actions) * task.dt,
            "final_distance": float(task.distance_to_goal(x)),
            "min_clearance": float(np.min(task.clearance(states_arr))),
        },
    )


def success_rate(
    task: Point2DTask, policy: Policy, starts: np.ndarray, **kwargs
) -> float:
    """Fraction of successful :func:`rollout` s from each row of ``starts`` ``(N, 2)``.

    Keyword arguments are passed to :func:`rollout` (``mode``, ``rng``,
    ``max_time``); one ``rng`` is shared by all rollouts.
    """
    starts = np.asarray(starts, dtype=float)
    if starts.ndim != 2 or starts.shape[1] != 2 or len(starts) == 0:
        raise InvalidInputError(f"starts must be a non-empty (N, 2) array, got {starts.shape}")
    return float(np.mean([rollout(task, policy, s, **kwargs).success for s in starts]))

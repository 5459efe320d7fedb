"""Admissible Panda configurations: the task's own checks plus the collision world's, and the load-time hook."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from robot.errors import TaskError

from .collision import CollisionWorld
from .model import load_panda

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["REGION_CHECK_DRAWS", "feasibility_margin", "infeasibility", "validate_task"]

#: Draws of the load-time region check: a region with no feasible start in this many
#: (an acceptance below ~5 %) is refused.
REGION_CHECK_DRAWS = 60


def infeasibility(task: PandaTask, q: np.ndarray, world: CollisionWorld | None = None) -> str | None:
    """Why ``q`` is not an admissible configuration of ``task``, or ``None`` when it is.

    Checks, in order: finite and of length 7, inside the model's joint
    limits, cup tilt ≤ ``tolerances.tilt`` (:meth:`PandaTask.configuration_violation`),
    and every collision pair at least ``tolerances.collision_margin`` apart.

    Args:
        task: the task.
        q: ``(7,)`` configuration.
        world: the task's collision world (built when ``None``).

    Returns:
        A short reason such as ``"in collision between panda_link5 and
        box_top (distance -0.004 m < margin 0.01 m)"``, or ``None``.
    """
    reason = task.configuration_violation(q)
    if reason is not None:
        return reason
    q = np.asarray(q, dtype=float)
    world = CollisionWorld(load_panda(), task) if world is None else world
    d = world.distances(q)
    margin = task.tolerances.collision_margin
    k = int(np.argmin(d)) if d.size else -1
    if k >= 0 and d[k] < margin:
        a, b = world.pairs[k]
        what = "in collision" if d[k] < 0 else "too close"
        return f"{what} between {a} and {b} (distance {d[k]:.4f} m < margin {margin} m)"
    return None


def feasibility_margin(task: PandaTask, world: CollisionWorld, q: np.ndarray) -> float:
    """``min(q − low, high − q, d_min(q) − m, θ_tol − θ(q))``: ``≥ 0`` iff ``q`` is an admissible start.

    ``[low, high]`` is the query region (inside the joint limits), ``d_min``
    the smallest FCL signed distance of all collision pairs, ``m`` the
    collision margin and ``θ`` the cup's tilt (units: rad and m mixed; only
    the sign is meaningful).
    """
    from .kinematics import tilt

    limits = float(min(np.min(q - task.low), np.min(task.high - q)))
    th = float(tilt(task.cup_pose(q)[1]))
    clearance = world.min_distance(q) - task.tolerances.collision_margin
    return min(limits, clearance, task.tolerances.tilt - th)


def validate_task(task: PandaTask) -> None:
    """The load-time check of :class:`robot.registry.TaskKind`: every start and the goal configuration admissible.

    Raises:
        TaskError: ``"<source>: demonstrations.starts[i]: <reason>"`` or
            ``"<source>: target.configuration: <reason>"`` (:func:`infeasibility`).
    """
    world = CollisionWorld(load_panda(), task)
    for i, q in enumerate(task.demonstration_starts):
        reason = infeasibility(task, q, world)
        if reason is not None:
            raise TaskError(f"{task.source}: demonstrations.starts[{i}]: {reason}")
    q = task.target.configuration
    if q is not None:
        reason = infeasibility(task, q, world)
        if reason is not None:
            raise TaskError(f"{task.source}: target.configuration: {reason}")
    if task.region_of_interest is not None:
        from models.errors import InfeasibleError

        from .starts import RegionStartSampler

        try:
            RegionStartSampler(task, lambda q: feasibility_margin(task, world, q)).sample(
                np.random.default_rng(0), max_draws=REGION_CHECK_DRAWS)
        except InfeasibleError as exc:
            raise TaskError(f"{task.source}: region_of_interest: {exc}") from None

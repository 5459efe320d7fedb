"""How the cup enters the box: the side, the pre-insertion point, the goal configuration and the straight insertion path."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from models.errors import InfeasibleError, SolverError
from planner.constraints.numeric import NumericCallback

from .collision import CollisionWorld
from .kinematics import solve_cup_ik, symbolic_fk
from .knots import KnotOptimiser
from .model import HAND_FRAME, PandaModel, load_panda
from .rollout import world_for

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["choose_side", "goal_configuration", "insertion_path", "pre_insertion_point", "teacher_optimiser"]


#: Sides of the box the cup can enter through (it cannot come up through the floor).
_ENTRY_SIDES = ("-x", "+x", "-y", "+y", "+z")


def choose_side(task: PandaTask, cup_position: np.ndarray) -> str:
    """The open side whose face plane the cup is furthest in front of.

    With ``c`` the cavity centre, ``n_s`` the outward normal and ``h_s`` the
    cavity's half extent along it, the side maximising ``(p − c)·n_s − h_s``
    (the signed distance of ``p`` beyond the face plane) among the open sides
    other than the floor ``"-z"``.

    Raises:
        InfeasibleError: the box has no open side to enter through.
    """
    box = task.box
    sides = [s for s in box.open_sides if s in _ENTRY_SIDES]
    if not sides:
        raise InfeasibleError(f"the box has no open side to enter through (open sides: {list(box.open_sides)})")
    p = np.asarray(cup_position, dtype=float) - box.position
    return max(sides, key=lambda s: float(p @ box.outward_normal(s)) - _half_extent(task, s))


def _half_extent(task: PandaTask, side: str) -> float:
    axis = "xyz".index(side[1])
    return float(task.box.inner_size[axis]) / 2


def pre_insertion_point(task: PandaTask, side: str, clearance: float = 0.05) -> np.ndarray:
    """``p_pre = p* + a n_s``: the cup entirely outside face ``side``, ``clearance`` beyond it.

    ``a`` is the distance from the target to the face plane plus the wall
    thickness (the top and bottom plates overhang the open faces by it), plus
    the cup's extent along ``n_s`` (its radius for a side face, half its
    height for the top), plus ``clearance``.
    """
    n = task.box.outward_normal(side)
    to_face = _half_extent(task, side) - float((task.target.position - task.box.position) @ n)
    extent = task.cup.height / 2 if side == "+z" else task.cup.radius
    return task.target.position + (to_face + task.box.wall_thickness + extent + clearance) * n


@functools.lru_cache(maxsize=16)
def goal_configuration(task: PandaTask) -> np.ndarray:
    """The arm configuration holding the cup at the target (cached per task, read-only).

    ``task.target.configuration`` if given, otherwise an upright IK
    (:func:`robot.panda.kinematics.solve_cup_ik`) with heading
    ``task.target.yaw``: first without collisions from every initial start,
    keeping the solution nearest (in joint space) to the start it came from —
    the posture of the demonstrations' family, which the task-space IK layer
    then pulls its null space toward (IPOPT from the start whose *cup* is
    nearest can swing the base and elbow round to another branch of the
    IK) — then from that solution
    with clearance ``≥ task.teacher_clearance`` (default ``collision_margin + 1 cm``);
    the next nearest free solution when that fails.

    Raises:
        SolverError: no IK solution was found.
    """
    if task.target.configuration is not None:
        return task.target.configuration
    panda, world = load_panda(), world_for(task)
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    free = []
    for q0 in task.starts:
        res = solve_cup_ik(fk, task.target.position, q0, panda.lower, panda.upper, yaw=task.target.yaw)
        if res.success:
            free.append((float(np.linalg.norm(res.q - q0)), res.q))
    distances = NumericCallback("goal_distances", 7, world.n_pairs, fun_and_jac=world.distances_and_jacobian)
    clearance = task.tolerances.collision_margin + 0.01 if task.teacher_clearance is None else task.teacher_clearance
    res = None
    for _, q_free in sorted(free, key=lambda f: f[0]):
        res = solve_cup_ik(fk, task.target.position, q_free, panda.lower, panda.upper, yaw=task.target.yaw,
                           constraint=distances, constraint_lower=clearance)
        if res.success:
            break
    if res is None or not res.success:
        detail = ("no upright IK from any initial start" if res is None else
                  f"IK ended with {res.status} (position error {res.position_error:.4f} m, tilt {res.tilt:.4f} rad)")
        raise SolverError(f"no goal configuration for the target {task.target.position.tolist()}: {detail}")
    q = res.q.copy()
    q.setflags(write=False)
    return q


def teacher_optimiser(task: PandaTask, panda: PandaModel, world: CollisionWorld) -> KnotOptimiser:
    """The teacher's knot optimiser: knots within a third of the tilt tolerance, the path within half.

    Knots and probes keep ``task.teacher_clearance`` (default: the collision margin + 1 cm).
    """
    tol = task.tolerances.tilt
    clearance = task.teacher_clearance
    buffer = 0.01 if clearance is None else clearance - task.tolerances.collision_margin
    return KnotOptimiser(task, panda, world, plan_tilt=tol / 3, path_tilt=tol / 2, buffer=buffer)


@functools.lru_cache(maxsize=16)
def insertion_path(task: PandaTask, side: str, n_knots: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The straight insertion through ``side``, ending at :func:`goal_configuration` (cached per task).

    The cup centres are ``p_pre + (k/M)(p* − p_pre)``, ``k = 0..M`` (:func:`pre_insertion_point`);
    the knots solve the knot problem of :mod:`robot.panda.teacher` with the last one fixed at ``q_goal``.

    Returns:
        ``(knots (M+1, 7), cup centres (M+1, 3))``, read-only.

    Raises:
        DemonstrationError: no upright collision-free insertion exists.
    """
    panda, world = load_panda(), world_for(task)
    goal = goal_configuration(task)
    p_pre, p_goal = pre_insertion_point(task, side), task.target.position
    line = p_pre + np.arange(n_knots + 1)[:, None] / n_knots * (p_goal - p_pre)
    fixed = np.zeros(n_knots + 1, dtype=bool)
    fixed[-1] = True
    res = teacher_optimiser(task, panda, world).optimise(np.tile(goal, (n_knots + 1, 1)), fixed, cup_line=line)
    for a in (res.knots, line):
        a.setflags(write=False)
    return res.knots, line

"""Execute joint-velocity commands on the simulated Panda, and roll out a policy.

The plant shared by the teacher and the rollouts (:class:`ArmSimulation`):
every control period ``dt`` the command ``u_t`` becomes the position target
of MuJoCo's joint servos,

    q_ref = clip(q_t + dt · u_t, lower, upper),

held for ``n_substeps`` physics steps. The state ``q_{t+1}`` is read back
from the simulation. Contacts are checked after every physics step and at
the end of the period; the cup's pose is MuJoCo's pose of the ``"cup"`` body.

A rollout (:func:`rollout`) succeeds when the cup centre comes within
``tolerances.position`` of the target, upright, before ``max_time``, with the
cup axis never tilted beyond ``tolerances.tilt`` and no contact at all.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import mujoco
import numpy as np

from models.errors import InfeasibleError, InvalidInputError
from robot.demonstration import Rollout

from .collision import CUP, CollisionWorld
from .kinematics import tilt
from .model import ARM_JOINTS, PandaModel, load_panda
from .scene import build_scene, contacts, set_configuration

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = [
    "MODES",
    "PHYSICS_STEP",
    "REASONS",
    "ArmSimulation",
    "Policy",
    "rollout",
    "rollouts",
    "scene_for",
    "start_violation",
    "success_rate",
    "world_for",
]

#: How an action is drawn from the policy at each step.
MODES = ("mean", "sample")
#: Reasons of a failed rollout.
REASONS = ("collision", "tilted", "timeout", "invalid action")
#: Largest physics step (s). 5 ms tracks the servos within 1 mrad of a 2 ms simulation.
PHYSICS_STEP = 0.005


@runtime_checkable
class Policy(Protocol):
    """Anything mapping configurations ``(N, 7)`` to joint-velocity commands ``(N, 7)``."""

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Mean command ``E[u | q]`` for each row of ``X``."""
        ...

    def sample(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One command ``u ~ p(u | q)`` for each row of ``X``."""
        ...


@functools.lru_cache(maxsize=8)
def scene_for(task: PandaTask) -> mujoco.MjModel:
    """The compiled MuJoCo scene of ``task``, built once per task object.

    Its physics step is ``dt / n`` with ``n = ⌈dt / PHYSICS_STEP⌉`` so that a
    control period is a whole number of steps.
    """
    n = max(1, math.ceil(task.dt / PHYSICS_STEP - 1e-9))
    return build_scene(load_panda(), task, timestep=task.dt / n)


@functools.lru_cache(maxsize=8)
def world_for(task: PandaTask) -> CollisionWorld:
    """The FCL collision world of ``task``, built once per task object (not thread-safe)."""
    return CollisionWorld(load_panda(), task)


def start_violation(task: PandaTask, q: np.ndarray, world: CollisionWorld) -> str | None:
    """Why the arm cannot start at ``q``, or ``None``.

    A start must be within the joint limits, hold the cup within the tilt
    tolerance, and touch nothing (FCL signed distance ``≥ 0``; a start closer
    than the collision margin is accepted, the motion then moves away).

    Args:
        task: the task.
        q: ``(7,)`` finite configuration.
        world: the task's collision world.

    Returns:
        A message naming the joint, the tilt, or the two bodies in collision.
    """
    panda = world.panda
    for j, name in enumerate(ARM_JOINTS):
        if not panda.lower[j] <= q[j] <= panda.upper[j]:
            return f"{name} = {q[j]:.4f} rad is outside its limits [{panda.lower[j]:.4f}, {panda.upper[j]:.4f}]"
    th = float(tilt(task.cup_pose(q)[1]))
    if th > task.tolerances.tilt:
        return f"the cup is not upright (tilt {th:.3f} rad > tolerance {task.tolerances.tilt} rad)"
    a, b, d = world.closest_pair(q)
    if d < 0:
        return f"{a} is in collision with {b} (signed distance {d:.4f} m)"
    return None


def _as_configuration(q: np.ndarray, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (7,) or not np.all(np.isfinite(q)):
        raise InvalidInputError(f"{what} must be 7 finite joint angles, got {np.asarray(q).tolist()}")
    return q


class ArmSimulation:
    """One MuJoCo simulation of the arm driven by joint-velocity commands (the plant).

    Args:
        task: the task.
        start: ``(7,)`` initial configuration (at rest).
        model: the compiled scene (default :func:`scene_for`); ``task.dt``
            must be a whole number of its physics steps.
    """

    def __init__(self, task: PandaTask, start: np.ndarray, model: mujoco.MjModel | None = None) -> None:
        self.task = task
        self.model = scene_for(task) if model is None else model
        ratio = task.dt / self.model.opt.timestep
        self.n_substeps = int(round(ratio))
        if self.n_substeps < 1 or abs(ratio - self.n_substeps) > 1e-6:
            raise InvalidInputError(
                f"dt = {task.dt} s is not a whole number of physics steps of {self.model.opt.timestep} s"
            )
        self.data = mujoco.MjData(self.model)
        self.cup_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, CUP)
        self.lower = self.model.jnt_range[:, 0].copy()
        self.upper = self.model.jnt_range[:, 1].copy()
        set_configuration(self.model, self.data, start)

    @property
    def q(self) -> np.ndarray:
        """``(7,)`` current configuration (a copy)."""
        return self.data.qpos.copy()

    def cup_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), rotation (3, 3))`` of the cup frame in the simulation."""
        return self.data.xpos[self.cup_body].copy(), self.data.xmat[self.cup_body].reshape(3, 3).copy()

    def cup_tilt(self) -> float:
        """Angle of the cup axis from the vertical (rad)."""
        return float(tilt(self.data.xmat[self.cup_body].reshape(3, 3)))

    def cup_error(self) -> float:
        """Distance from the cup centre to the target (m)."""
        return float(np.linalg.norm(self.data.xpos[self.cup_body] - self.task.target.position))

    def contacts(self) -> list[tuple[str, str]]:
        """Penetrating contacts at the current state (:func:`robot.panda.scene.contacts`)."""
        return contacts(self.model, self.data)

    def step_to(self, q_ref: np.ndarray) -> list[tuple[str, str]]:
        """Servo toward ``q_ref`` (clipped to the joint range) for one control period.

        Returns:
            The geom pairs of the first contacts seen during the period
            (distinct, empty if none); the simulation then continues to the
            end of the period.
        """
        model, data = self.model, self.data
        data.ctrl[:] = np.minimum(np.maximum(q_ref, self.lower), self.upper)
        seen: list[tuple[str, str]] = []
        for _ in range(self.n_substeps):
            mujoco.mj_step(model, data)
            if data.ncon and not seen:
                seen = contacts(model, data)
        mujoco.mj_forward(model, data)  # poses and contacts of the state reached
        if data.ncon and not seen:
            seen = contacts(model, data)
        return list(dict.fromkeys(seen))


def rollout(task: PandaTask, policy: Policy, start: np.ndarray, **kwargs) -> Rollout:
    """Run ``policy`` as the joint-velocity command of the arm from ``start``: :func:`rollouts` of one start.

    Keyword arguments as :func:`rollouts`.
    """
    return rollouts(task, policy, _as_configuration(start, "rollout start")[None], **kwargs)[0]


def rollouts(
    task: PandaTask,
    policy: Policy,
    starts: np.ndarray,
    *,
    mode: str = "mean",
    rng: np.random.Generator | None = None,
    max_time: float | None = None,
    scene: mujoco.MjModel | None = None,
    max_speed: np.ndarray | float | None = None,
    world: CollisionWorld | None = None,
) -> list[Rollout]:
    """Run ``policy`` as the joint-velocity command of the arm from each row of ``starts``.

    One MuJoCo simulation per start, stepped together: every period ``dt`` the
    commands of the running rollouts are one call ``policy.predict(Q)``
    (``mode="mean"``) or ``policy.sample(Q, rng)`` on their configurations
    ``Q``, each row clipped to ``|u_j| ≤ max_speed_j``; the servo target is
    ``clip(q + dt·u, limits)``. The simulations do not interact, so a rollout
    is the same whether it runs alone or in a batch (up to the policy's own
    batch rounding; with ``mode="sample"`` the draws of one step share ``rng``).
    A rollout stops at the first of:

    - the cup is within ``tolerances.position`` of the target, upright (success);
    - MuJoCo reports a contact (``"collision"``);
    - the cup tilts beyond ``tolerances.tilt`` (``"tilted"``);
    - the command is not finite (``"invalid action"``);
    - ``max_time`` has elapsed (``"timeout"``).

    Args:
        task: the task.
        policy: see :class:`Policy`.
        starts: ``(N, 7)`` starts, within the joint limits, upright and touching nothing.
        mode: ``"mean"`` or ``"sample"``.
        rng: generator for ``mode="sample"`` (default: a fresh unseeded one).
        max_time: time limit in seconds (default ``task.max_time``).
        scene: a compiled scene of ``task`` to reuse (default :func:`scene_for`).
        max_speed: joint-speed clip (rad/s, default the Panda's velocity limits).
        world: the task's collision world for the start check (default :func:`world_for`).

    Returns:
        One :class:`Rollout` per start, with ``states`` ``(T+1, 7)`` (first row the start)
        and ``actions`` ``(T, 7)`` (the clipped commands actually applied);
        ``info`` holds the final cup error, the largest tilt and the contacts.

    Raises:
        InvalidInputError: bad ``mode``, ``starts``, ``max_time`` or action shape.
        InfeasibleError: a start is outside the limits, tilted or in collision.
    """
    if mode not in MODES:
        raise InvalidInputError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "sample" and rng is None:
        rng = np.random.default_rng()
    max_time = task.max_time if max_time is None else float(max_time)
    if not (math.isfinite(max_time) and max_time > 0):
        raise InvalidInputError(f"max_time must be finite and > 0, got {max_time!r}")
    starts = np.asarray(starts, dtype=float)
    if starts.ndim != 2 or starts.shape[1] != 7 or len(starts) == 0:
        raise InvalidInputError(f"starts must be a non-empty (N, 7) array, got {starts.shape}")
    panda: PandaModel = load_panda()
    world = world_for(task) if world is None else world
    for start in starts:
        q = _as_configuration(start, "rollout start")
        reason = start_violation(task, q, world)
        if reason is not None:
            raise InfeasibleError(f"rollout start {np.round(q, 4).tolist()} is infeasible: {reason}")
    limit = np.broadcast_to(
        np.asarray(panda.velocity_limit if max_speed is None else max_speed, dtype=float), (7,)
    )
    sims = [ArmSimulation(task, q, scene) for q in starts]
    dt, tol_p, tol_tilt = task.dt, task.tolerances.position, task.tolerances.tilt
    states = [[sim.q] for sim in sims]
    actions: list[list[np.ndarray]] = [[] for _ in sims]
    reasons = ["timeout"] * len(sims)
    touched: list[list] = [[] for _ in sims]
    max_tilt = [sim.cup_tilt() for sim in sims]
    running = list(range(len(sims)))
    name = "predict" if mode == "mean" else "sample"
    for _ in range(math.ceil(max_time / dt - 1e-9)):
        for i in running:
            if sims[i].cup_error() <= tol_p:
                reasons[i] = ""
        running = [i for i in running if reasons[i] == "timeout"]
        if not running:
            break
        Q = np.array([states[i][-1] for i in running])
        U = np.asarray(policy.predict(Q) if mode == "mean" else policy.sample(Q, rng), dtype=float)
        if U.shape != Q.shape:
            raise InvalidInputError(f"policy.{name} must return {Q.shape} for {len(Q)} states, got {U.shape}")
        for i, q, u in zip(running, Q, U):
            if not np.all(np.isfinite(u)):
                reasons[i] = "invalid action"
                continue
            u = np.minimum(np.maximum(u, -limit), limit)
            sim = sims[i]
            touched[i] = sim.step_to(q + dt * u)
            states[i].append(sim.q)
            actions[i].append(u)
            th = sim.cup_tilt()
            max_tilt[i] = max(max_tilt[i], th)
            if touched[i]:
                reasons[i] = "collision"
            elif th > tol_tilt:
                reasons[i] = "tilted"
        running = [i for i in running if reasons[i] == "timeout"]
    else:
        for i in running:
            if sims[i].cup_error() <= tol_p:
                reasons[i] = ""
    out = []
    for i, sim in enumerate(sims):
        error = sim.cup_error()
        out.append(Rollout(
            states=np.array(states[i]),
            actions=np.array(actions[i]).reshape(-1, 7),
            success=reasons[i] == "",
            reached=bool(error <= tol_p and sim.cup_tilt() <= tol_tilt),
            collided=reasons[i] == "collision",
            reason=reasons[i],
            info={
                "mode": mode,
                "steps": len(actions[i]),
                "time": len(actions[i]) * dt,
                "final_cup_error": error,
                "max_tilt": max_tilt[i],
                "contacts": [list(c) for c in touched[i]],
            },
        ))
    return out


def success_rate(task: PandaTask, policy: Policy, starts: np.ndarray, **kwargs) -> float:
    """Fraction of successful :func:`rollouts` from the rows of ``starts`` ``(N, 7)``, stepped together.

    Keyword arguments are passed to :func:`rollouts` (one ``rng`` is shared by all rollouts), which checks ``starts``.
    """
    return float(np.mean([r.success for r in rollouts(task, policy, starts, **kwargs)]))

r"""The MuJoCo world of a :class:`~robot.point2d.task.Point2DTask`.

A point mass (a small sphere) moves on two slide joints ``x`` and ``y`` in the
plane ``z = 0``, driven by two velocity actuators. Each actuator applies the
force

.. math::
    f_i = k_v (u_i - \dot q_i),

so the velocity follows the command ``u`` with time constant ``m / k_v``.
The actuators realise ``clip(g u + w_t, -u_max, u_max)``: the task's ``[simulator]``
gain ``g`` and actuation noise ``w_t`` (:func:`actuation_noise`; zero by default).
Obstacles are boxes of the task's (real, not inflated) size with a z extent;
the goal is a non-colliding site. Gravity is off.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from models.errors import InvalidInputError
from robot.point2d.task import Point2DTask

__all__ = ["POINT_RADIUS", "PointScene", "actuation_noise", "build_scene", "scene_for"]

#: Radius of the point's sphere: a contact exists when ``clearance(x) < POINT_RADIUS``.
POINT_RADIUS = 0.01
#: Mass of the point, kg.
POINT_MASS = 1.0
#: Largest physics step, s; the control period ``dt`` is split into equal substeps.
MAX_TIMESTEP = 0.005
#: Half height of the obstacle boxes, m.
OBSTACLE_HALF_HEIGHT = 0.1


@dataclass(frozen=True, eq=False)
class PointScene:
    """A compiled MuJoCo model of the task, with the ids needed to drive it.

    Attributes:
        task: the task it was built from.
        model: the compiled ``MjModel`` (shared; do not modify).
        n_substeps: physics steps per control period ``task.dt``.
        point_geom: geom id of the point's sphere.
        obstacle_geoms: geom ids of the obstacles, in task order.
    """

    task: Point2DTask
    model: mujoco.MjModel
    n_substeps: int
    point_geom: int
    obstacle_geoms: tuple[int, ...]

    def make_data(self, start: np.ndarray) -> mujoco.MjData:
        """A fresh ``MjData`` at rest at ``start`` (positions and contacts computed)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = start
        data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, data)
        return data

    def in_contact(self, data: mujoco.MjData) -> bool:
        """Whether the contacts currently in ``data`` include point–obstacle pairs."""
        if data.ncon == 0:
            return False
        obstacles = set(self.obstacle_geoms)
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 == self.point_geom and g2 in obstacles) or (
                g2 == self.point_geom and g1 in obstacles
            ):
                return True
        return False

    def step(self, data: mujoco.MjData, u: np.ndarray, noise: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Apply the velocity command ``u`` for one control period.

        Contacts are checked at every physics substep and at the final
        position, so a contact anywhere along the period is reported.

        Args:
            data: the simulation state, advanced in place.
            u: ``(2,)`` commanded velocity (clipped by the actuators' range).
            noise: ``(2,)`` actuation noise added to the realised command before that clip
                (a row of :func:`actuation_noise`; ``None``: none).

        Returns:
            The new position ``(2,)`` read from ``qpos`` and whether any
            point–obstacle contact occurred during the period.
        """
        model = self.model
        data.ctrl[:] = self.task.simulator.actuator_gain * np.asarray(u) + (0.0 if noise is None else noise)
        contact = False
        for _ in range(self.n_substeps):
            mujoco.mj_step(model, data)  # collision is computed at the pre-step state
            if data.ncon and not contact:
                contact = self.in_contact(data)
        mujoco.mj_forward(model, data)  # contacts at the final position
        if data.ncon and not contact:
            contact = self.in_contact(data)
        return data.qpos.copy(), contact

    @property
    def ctrl_limit(self) -> float:
        """Per-axis actuator limit ``|u_i| <= ctrl_limit``."""
        return float(self.model.actuator_ctrlrange[0, 1])


def actuation_noise(task: Point2DTask, start: np.ndarray, n_steps: int) -> np.ndarray | None:
    r"""The simulated actuators' noise along a rollout or demonstration from ``start``.

    :math:`w_t \sim \mathcal N(0, (\sigma u_{\max})^2 I_2)` for the periods :math:`t = 0 .. n-1`,
    with :math:`\sigma` = ``[simulator] actuation_noise`` and :math:`u_{\max}` = ``[rollout] max_speed``.
    The generator is seeded with the start's float64 bytes, so the noise from a start is a fixed
    sequence: an evaluation is deterministic and every strategy meets the same noise from the
    same held-out start, and MuJoCo and :meth:`~robot.point2d.planning_model.PointPlanningModel.of_simulator`
    draw the same one.

    Args:
        task: the task (its ``[simulator]`` and ``[rollout]`` tables).
        start: ``(2,)`` the start.
        n_steps: periods to draw.

    Returns:
        ``(n_steps, 2)`` noise, or ``None`` when ``actuation_noise`` is 0.
    """
    sigma = task.simulator.actuation_noise
    if sigma == 0.0:
        return None
    seed = np.frombuffer(np.ascontiguousarray(start, dtype=np.float64).tobytes(), dtype=np.uint32)
    return sigma * task.rollout.max_speed * np.random.default_rng(seed).standard_normal((int(n_steps), 2))


def build_scene(task: Point2DTask) -> PointScene:
    """Build and compile the MuJoCo model of ``task`` with ``mujoco.MjSpec``.

    Args:
        task: the task.

    Returns:
        The compiled scene. The physics timestep is ``dt / n`` with the
        smallest ``n`` such that it is at most :data:`MAX_TIMESTEP`.
    """
    if not isinstance(task, Point2DTask):
        raise InvalidInputError(f"build_scene needs a Point2DTask, got {type(task).__name__}")
    n_sub = max(1, math.ceil(task.dt / MAX_TIMESTEP - 1e-9))
    spec = mujoco.MjSpec()
    spec.modelname = task.name
    spec.option.timestep = task.dt / n_sub
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    world = spec.worldbody
    body = world.add_body(name="point", pos=[0.0, 0.0, 0.0])
    body.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0])
    body.add_joint(name="y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 1.0, 0.0])
    body.add_geom(name="point", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                  size=[POINT_RADIUS, 0.0, 0.0], mass=POINT_MASS, rgba=[0.1, 0.3, 0.9, 1.0])

    for j, o in enumerate(task.obstacles):
        world.add_geom(name=f"obstacle{j}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       pos=[o.center[0], o.center[1], 0.0],
                       size=[o.half_size[0], o.half_size[1], OBSTACLE_HALF_HEIGHT],
                       rgba=[0.6, 0.2, 0.2, 1.0])
    world.add_site(name="goal", pos=[task.goal[0], task.goal[1], 0.0],
                   size=[task.goal_tolerance, 0.0, 0.0], rgba=[0.1, 0.8, 0.1, 0.4])

    limit = task.rollout.max_speed
    for axis in ("x", "y"):
        act = spec.add_actuator(name=f"v{axis}", target=axis, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=POINT_MASS * task.simulated_servo_rate)
        act.ctrllimited = True
        act.ctrlrange = [-limit, limit]

    model = spec.compile()
    return PointScene(
        task=task,
        model=model,
        n_substeps=n_sub,
        point_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "point"),
        obstacle_geoms=tuple(
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{j}")
            for j in range(len(task.obstacles))
        ),
    )


@functools.lru_cache(maxsize=16)
def scene_for(task: Point2DTask) -> PointScene:
    """The cached :func:`build_scene` of ``task`` (one compiled model per task)."""
    return build_scene(task)

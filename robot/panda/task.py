"""The Panda cup-in-a-box task: carry an upright cup into a box open on some of its sides.

The state is the arm configuration ``x = q`` (7 joints, fingers locked) and
the action the joint velocity ``u = q̇``. The task file's schema and its parser
are in :mod:`robot.panda.task_file`; the shapes in :mod:`robot.panda.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from robot.panda.geometry import BoxObstacle, CupSpec, CupTarget, OpenBox, frozen_array
from robot.panda.kinematics import frame_pose, tilt
from robot.panda.model import ARM_JOINTS, HAND_FRAME, load_panda
from robot.tasks.region_of_interest import RegionOfInterest

__all__ = ["CUP_POSE", "HELD_OUT_N", "HELD_OUT_SEED", "POLICY_SPACES", "PandaTask", "Tolerances"]

#: Coordinates of the cup pose: the region of interest's and the task-space policy's state.
CUP_POSE = ("cup_x", "cup_y", "cup_z", "cup_yaw")
#: Held-out starts of a task that does not set ``[held_out] n`` / ``seed``.
HELD_OUT_N, HELD_OUT_SEED = 30, 20240611
#: Representations of the learned policy (``[policy] space``).
POLICY_SPACES = ("joint", "task")


@dataclass(frozen=True)
class Tolerances:
    """Task tolerances.

    Attributes:
        tilt: max angle between the cup axis and the world vertical (rad).
        position: goal reached when ``‖p_cup − p_target‖ ≤ position`` (m).
        collision_margin: clearance every configuration must keep from the
            obstacles and between non-adjacent links (m).
    """

    tilt: float = 0.15
    position: float = 0.02
    collision_margin: float = 0.01


# ----------------------------------------------------------------------------- task


@dataclass(frozen=True, eq=False)
class PandaTask:
    """A Franka Panda must carry an upright cup into a box without touching anything.

    Instances compare and hash by identity (they hold numpy arrays); compare
    :meth:`to_dict` outputs for value equality.

    Attributes:
        name: task name.
        dt: control period of demonstrations and rollouts (s).
        box: the hollow box receiving the cup.
        obstacles: other solid boxes (table, posts, shelves).
        cup: the held cup.
        target: the cup's goal.
        tolerances: tilt, goal and collision tolerances.
        query_lower, query_upper: ``(7,)`` joint ranges of the query region.
        demonstration_starts: ``(n, 7)`` starts of the initial demonstrations.
        max_time: seconds before a rollout is declared a timeout.
        policy_space: ``"joint"`` (``p(q̇ | q)``) or ``"task"`` (``p(v | φ(q))`` on the
            cup pose :data:`CUP_POSE`, executed through :mod:`robot.panda.task_space`).
        region_of_interest: cup poses where the policy must work (``None``: the
            whole query region, sampled uniformly in joint space).
        held_out_n, held_out_seed: number and seed of the held-out starts.
        teacher_clearance: distance the teacher keeps at its knots (m; ``None``:
            the collision margin + 1 cm).
        source: where the task was read from (for messages only).
    """

    kind: ClassVar[str] = "panda"
    state_dim: ClassVar[int] = 7
    action_dim: ClassVar[int] = 7
    #: Where :attr:`action_limit` comes from, and what to do about a recorded action above it.
    action_limit_name: ClassVar[str] = "the Panda's joint velocity limits (robot/panda/model.py, from its URDF)"
    action_limit_hint: ClassVar[str] = "they are the robot's, not a task setting: record the demonstration more slowly"

    name: str
    dt: float
    box: OpenBox
    obstacles: tuple[BoxObstacle, ...]
    cup: CupSpec
    target: CupTarget
    tolerances: Tolerances
    query_lower: np.ndarray
    query_upper: np.ndarray
    demonstration_starts: np.ndarray
    max_time: float = 10.0
    policy_space: str = "joint"
    region_of_interest: RegionOfInterest | None = None
    held_out_n: int = HELD_OUT_N
    held_out_seed: int = HELD_OUT_SEED
    teacher_clearance: float | None = None
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "query_lower", frozen_array(self.query_lower, (7,)))
        object.__setattr__(self, "query_upper", frozen_array(self.query_upper, (7,)))
        object.__setattr__(self, "demonstration_starts", frozen_array(self.demonstration_starts, (-1, 7)))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict:
        """The TOML-shaped table: ``parse_task(t.to_dict()).to_dict() == t.to_dict()`` (:func:`robot.panda.task_file.parse_task`)."""
        target: dict[str, Any] = {"position": self.target.position.tolist(), "yaw": self.target.yaw}
        if self.target.configuration is not None:
            target["configuration"] = self.target.configuration.tolist()
        return {
            "name": self.name,
            "kind": self.kind,
            "dt": self.dt,
            "box": {
                "position": self.box.position.tolist(),
                "yaw": self.box.yaw,
                "inner_size": self.box.inner_size.tolist(),
                "wall_thickness": self.box.wall_thickness,
                "open_sides": list(self.box.open_sides),
            },
            "obstacles": [
                {"name": o.name, "position": o.position.tolist(), "size": o.size.tolist(), "yaw": o.yaw}
                for o in self.obstacles
            ],
            "cup": {
                "radius": self.cup.radius,
                "height": self.cup.height,
                "offset": self.cup.offset.tolist(),
                "axis": self.cup.axis.tolist(),
                "forward": self.cup.forward.tolist(),
            },
            "target": target,
            "tolerances": {
                "tilt": self.tolerances.tilt,
                "position": self.tolerances.position,
                "collision_margin": self.tolerances.collision_margin,
            },
            "query_region": {"lower": self.query_lower.tolist(), "upper": self.query_upper.tolist()},
            "rollout": {"max_time": self.max_time},
            "demonstrations": {"starts": self.demonstration_starts.tolist()},
            "policy": {"space": self.policy_space},
            "held_out": {"n": self.held_out_n, "seed": self.held_out_seed},
            **({"teacher": {"clearance": self.teacher_clearance}} if self.teacher_clearance is not None else {}),
            **({"region_of_interest": self.region_of_interest.to_list()}
               if self.region_of_interest is not None else {}),
        }

    # ------------------------------------------------------------------ derived

    @property
    def starts(self) -> np.ndarray:
        """``(n, 7)`` starts of the initial demonstrations."""
        return self.demonstration_starts

    @property
    def length_unit(self) -> float:
        """1.0: the Panda's states are in metres and radians, its own units."""
        return 1.0

    @property
    def action_limit(self) -> np.ndarray:
        """``(7,)`` the joint velocity limits (rad/s) that rollouts clip the commands to (:func:`robot.panda.rollout.rollouts`)."""
        return np.asarray(load_panda().velocity_limit, dtype=float)

    @property
    def low(self) -> np.ndarray:
        """``(7,)`` lower corner of the query region (alias of :attr:`query_lower`)."""
        return self.query_lower

    @property
    def high(self) -> np.ndarray:
        """``(7,)`` upper corner of the query region (alias of :attr:`query_upper`)."""
        return self.query_upper

    def all_obstacles(self) -> tuple[BoxObstacle, ...]:
        """The box's walls followed by the other obstacles."""
        return self.box.walls() + self.obstacles

    def cup_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), rotation (3, 3))`` of the cup frame at ``q`` (pinocchio)."""
        return frame_pose(load_panda(), q, HAND_FRAME, self.cup.placement)

    def reached(self, q: np.ndarray) -> bool:
        """The cup centre is within ``tolerances.position`` of the target and upright."""
        p, R = self.cup_pose(q)
        return bool(
            np.linalg.norm(p - self.target.position) <= self.tolerances.position
            and tilt(R) <= self.tolerances.tilt
        )

    def configuration_violation(self, q: np.ndarray) -> str | None:
        """Why ``q`` is not an admissible configuration by the arm alone, or ``None``.

        Checks, in order: finite and of length 7, inside the model's joint
        limits, cup tilt ≤ ``tolerances.tilt``. The collision check, which
        needs the collision world, is :func:`robot.panda.feasibility.infeasibility`.

        Args:
            q: ``(7,)`` configuration.

        Returns:
            A short reason such as ``"cup not upright (tilt 1.571 rad >
            tolerance 0.15 rad)"``, or ``None``.
        """
        panda = load_panda()
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            return f"expected 7 finite joint values, got {np.asarray(q).tolist()}"
        for j, name in enumerate(ARM_JOINTS):
            if not panda.lower[j] <= q[j] <= panda.upper[j]:
                return (
                    f"{name} = {q[j]:.4f} rad outside its limits "
                    f"[{panda.lower[j]:.4f}, {panda.upper[j]:.4f}]"
                )
        th = float(tilt(self.cup_pose(q)[1]))
        if th > self.tolerances.tilt:
            return f"cup not upright (tilt {th:.3f} rad > tolerance {self.tolerances.tilt} rad)"
        return None

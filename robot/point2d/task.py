"""The 2D point-reaching task: a region, a goal and axis-aligned rectangular obstacles.

The task file's schema and its parser are in :mod:`robot.point2d.task_file`.
"""

from __future__ import annotations

import functools

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from models.errors import InfeasibleError, InvalidInputError
from robot.errors import TaskError
from robot.point2d.geometry import Rectangle, Region
from robot.tasks.geometry import box_signed_distance

__all__ = [
    "TeacherConfig",
    "RolloutConfig",
    "HeldOutConfig",
    "DynamicsConfig",
    "SimulatorConfig",
    "Point2DTask",
]

_Vec2 = tuple[float, float]


# ----------------------------------------------------------------------------- options


@dataclass(frozen=True)
class TeacherConfig:
    """Options of the simulated teacher (``[teacher]`` table)."""

    margin: float = 0.05
    speed: float = 0.5
    noise: float = 0.0
    approach_radius: float = 0.2
    max_time: float = 60.0


@dataclass(frozen=True)
class RolloutConfig:
    """Options of policy rollouts (``[rollout]`` table)."""

    max_time: float = 10.0
    max_speed: float = 1.0


@dataclass(frozen=True)
class HeldOutConfig:
    """The fixed held-out starts used for evaluation (``held_out`` table)."""

    n: int = 50
    seed: int = 0
    min_goal_distance: float = 0.3


@dataclass(frozen=True)
class DynamicsConfig:
    """The point's nominal dynamics (``[dynamics]`` table): the planning model's, and the simulator's
    unless ``[simulator]`` says otherwise (docs/math.md §10)."""

    servo_rate: float = 100.0


@dataclass(frozen=True)
class SimulatorConfig:
    """The simulated world's dynamics where they differ from the nominal ones (``[simulator]`` table).

    Attributes:
        servo_rate: ``k_v / m`` of the simulated point (``None``: the nominal ``dynamics.servo_rate``).
        actuator_gain: the simulated actuators realise this times the (clipped) command.
        actuation_noise: ``σ``, the std of the Gaussian noise added to each axis of every realised
            command, as a fraction of ``[rollout] max_speed`` (then clipped to the actuators' range;
            drawn by :func:`robot.point2d.scene.actuation_noise`, a fixed sequence per start).
    """

    servo_rate: float | None = None
    actuator_gain: float = 1.0
    actuation_noise: float = 0.0


# ----------------------------------------------------------------------------- task


@dataclass(frozen=True)
class Point2DTask:
    """A point in the plane must reach ``goal`` from anywhere in ``region``, avoiding obstacles.

    The state is the position ``x = (p_x, p_y)`` and the action the commanded
    velocity ``u = (v_x, v_y)``, both of dimension 2.

    Attributes:
        name: task name.
        dt: control period of demonstrations and rollouts, seconds.
        region: where the policy must generalise.
        goal: goal position.
        goal_tolerance: the goal is reached when ``||x - goal|| <= goal_tolerance``.
        obstacles: the (real, not inflated) rectangles.
        demonstration_starts: starts of the initial demonstrations of a simulated run
            (empty for a task of recorded demonstrations only).
        teacher: teacher options.
        rollout: rollout options.
        query_margin: clearance a query must keep from every obstacle (the
            ``[query]`` table's, by default the teacher's margin).
        held_out: configuration of :func:`robot.point2d.held_out.held_out_starts`.
        dynamics: the nominal dynamics (what the planning model assumes).
        simulator: the simulated world's dynamics where they differ from ``dynamics``.
        source: where the task was read from (for messages only).
    """

    kind: ClassVar[str] = "point2d"
    state_dim: ClassVar[int] = 2
    action_dim: ClassVar[int] = 2
    #: Where :attr:`action_limit` is set, and what to do about a recorded action above it.
    action_limit_name: ClassVar[str] = "[rollout] max_speed"
    action_limit_hint: ClassVar[str] = ("raise [rollout] max_speed in the task file if the robot moves that fast, "
                                        "else record the demonstration more slowly")

    name: str
    dt: float
    region: Region
    goal: _Vec2
    goal_tolerance: float
    obstacles: tuple[Rectangle, ...]
    demonstration_starts: tuple[_Vec2, ...] = ()
    teacher: TeacherConfig = TeacherConfig()
    rollout: RolloutConfig = RolloutConfig()
    query_margin: float = 0.05
    held_out: HeldOutConfig = HeldOutConfig()
    dynamics: DynamicsConfig = DynamicsConfig()
    simulator: SimulatorConfig = SimulatorConfig()
    source: str = field(default="", compare=False)

    @property
    def simulated_servo_rate(self) -> float:
        """The servo rate of the simulated world (``simulator.servo_rate``, else the nominal one)."""
        rate = self.simulator.servo_rate
        return self.dynamics.servo_rate if rate is None else rate

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict:
        """The TOML-shaped table; ``parse_task(t.to_dict()) == t`` (:func:`robot.point2d.task_file.parse_task`).

        A task without starts has no ``demonstrations`` table (an empty ``starts`` list is refused).
        """
        data = {
            "name": self.name,
            "kind": self.kind,
            "dt": self.dt,
            "region": {"low": list(self.region.low), "high": list(self.region.high)},
            "goal": {"position": list(self.goal), "tolerance": self.goal_tolerance},
            "obstacles": [
                {"center": list(o.center), "half_size": list(o.half_size)} for o in self.obstacles
            ],
            "demonstrations": {"starts": [list(s) for s in self.demonstration_starts]},
            "teacher": asdict(self.teacher),
            "rollout": asdict(self.rollout),
            "query": {"margin": self.query_margin},
            "held_out": asdict(self.held_out),
            "dynamics": asdict(self.dynamics),
            "simulator": {k: v for k, v in asdict(self.simulator).items() if v is not None},
        }
        if not self.demonstration_starts:
            del data["demonstrations"]
        return data

    # ------------------------------------------------------------------ units

    @property
    def length_unit(self) -> float:
        r"""The task's own length unit :math:`\ell`: half the region's largest side (docs/math.md, "Units").

        The learner works on the task divided by :math:`\ell` (:meth:`scaled`), so that a task
        file and its demonstrations written in any length unit give the same verdicts and queries
        scaled by the same factor.
        """
        return 0.5 * float(np.max(np.subtract(self.region.high, self.region.low)))

    @property
    def action_limit(self) -> np.ndarray:
        """``(2,)`` the actuators' range ``|u_i| <= rollout.max_speed`` that rollouts clip the commands to."""
        return np.full(2, self.rollout.max_speed)

    def scaled(self, factor: float) -> Point2DTask:
        """The same task with every length multiplied by ``factor`` (times unchanged).

        Lengths are the region, the goal and its tolerance, the obstacles, the starts, the
        teacher's margin, speed, noise and approach radius, the rollout's speed limit, the query
        margin and the held-out starts' goal distance; ``dt`` and the time limits stay.

        Raises:
            InvalidInputError: ``factor`` is not finite and positive.
        """
        f = float(factor)
        if not (np.isfinite(f) and f > 0):
            raise InvalidInputError(f"scale factor must be finite and > 0, got {factor!r}")

        def v(p):
            return (p[0] * f, p[1] * f)

        t, r, h = self.teacher, self.rollout, self.held_out
        return Point2DTask(
            name=self.name, dt=self.dt, region=Region(v(self.region.low), v(self.region.high)),
            goal=v(self.goal), goal_tolerance=self.goal_tolerance * f,
            obstacles=tuple(Rectangle(v(o.center), v(o.half_size)) for o in self.obstacles),
            demonstration_starts=tuple(v(s) for s in self.demonstration_starts),
            teacher=TeacherConfig(margin=t.margin * f, speed=t.speed * f, noise=t.noise * f,
                                  approach_radius=t.approach_radius * f, max_time=t.max_time),
            rollout=RolloutConfig(max_time=r.max_time, max_speed=r.max_speed * f),
            query_margin=self.query_margin * f,
            held_out=HeldOutConfig(n=h.n, seed=h.seed, min_goal_distance=h.min_goal_distance * f),
            dynamics=self.dynamics, simulator=self.simulator,  # rates, a gain, a fraction: no length in them
            source=self.source,
        )

    # ------------------------------------------------------------------ arrays

    @property
    def low(self) -> np.ndarray:
        """``(2,)`` lower corner of the region."""
        return np.array(self.region.low)

    @property
    def high(self) -> np.ndarray:
        """``(2,)`` upper corner of the region."""
        return np.array(self.region.high)

    @property
    def goal_position(self) -> np.ndarray:
        """``(2,)`` goal."""
        return np.array(self.goal)

    @property
    def starts(self) -> np.ndarray:
        """``(n, 2)`` starts of the initial demonstrations (``(0, 2)`` without ``[demonstrations]``)."""
        return np.array(self.demonstration_starts, dtype=float).reshape(-1, 2)

    def simulation_starts(self) -> np.ndarray:
        """``(n, 2)`` starts of a simulated run's first demonstrations (:attr:`starts`, which must not be empty).

        Raises:
            TaskError: the task has no ``[demonstrations] starts`` (a task for recorded demonstrations only).
        """
        if not self.demonstration_starts:
            raise TaskError(f"task {self.name!r} has no [demonstrations] starts: a simulated run needs them "
                            f"(a session takes recorded demonstrations instead)")
        return self.starts

    # ------------------------------------------------------------------ geometry

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        """Exact signed distance of each point to each obstacle (negative inside).

        Args:
            x: ``(N, 2)`` points, or one ``(2,)`` point.

        Returns:
            ``(N, n_obstacles)`` (or ``(n_obstacles,)`` for one point).
        """
        pts, single = _points(x)
        d = np.zeros((len(pts), 0))
        if self.obstacles:
            d = box_signed_distance(pts, *self._obstacle_arrays)
        return d[0] if single else d

    @functools.cached_property
    def _obstacle_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The obstacles' centres and half sizes, ``(M, 2)`` each (read-only)."""
        centers = np.array([o.center for o in self.obstacles], dtype=float).reshape(-1, 2)
        halves = np.array([o.half_size for o in self.obstacles], dtype=float).reshape(-1, 2)
        centers.setflags(write=False)
        halves.setflags(write=False)
        return centers, halves

    def clearance(self, x: np.ndarray) -> np.ndarray | float:
        r"""Distance to the nearest obstacle, :math:`\min_j d_j(x)` (``+inf`` without obstacles).

        Args:
            x: ``(N, 2)`` points, or one ``(2,)`` point.

        Returns:
            ``(N,)`` clearances, or a float for one point.
        """
        pts, single = _points(x)
        d = self.signed_distance(pts)
        c = d.min(axis=1) if d.shape[1] else np.full(len(pts), np.inf)
        return float(c[0]) if single else c

    def is_free(self, x: np.ndarray, margin: float = 0.0) -> np.ndarray | bool:
        """Inside the region and at least ``margin`` away from every obstacle.

        Args:
            x: ``(N, 2)`` points, or one ``(2,)`` point.
            margin: required clearance.

        Returns:
            ``(N,)`` mask, or a bool for one point.
        """
        pts, single = _points(x)
        ok = self.region.contains(pts) & (self.clearance(pts) >= margin)
        return bool(ok[0]) if single else ok

    def distance_to_goal(self, x: np.ndarray) -> np.ndarray | float:
        """Euclidean distance to the goal, ``(N,)`` or a float for one point."""
        pts, single = _points(x)
        d = np.linalg.norm(pts - self.goal_position, axis=1)
        return float(d[0]) if single else d

    def reached(self, x: np.ndarray) -> np.ndarray | bool:
        """``||x - goal|| <= goal_tolerance``, ``(N,)`` or a bool for one point."""
        d = self.distance_to_goal(x)
        if isinstance(d, np.ndarray):
            return d <= self.goal_tolerance
        return bool(d <= self.goal_tolerance)

    def sample_free(
        self, n: int, rng: np.random.Generator, margin: float | None = None
    ) -> np.ndarray:
        """``n`` points drawn uniformly from ``{x in region : clearance(x) >= margin}``.

        Rejection sampling from the uniform distribution on the region, so the
        result is exactly uniform on the free set.

        Args:
            n: number of points.
            rng: random generator.
            margin: required clearance (default :attr:`query_margin`).

        Raises:
            InfeasibleError: the free set is (numerically) empty.
        """
        if n < 0:
            raise InvalidInputError(f"sample_free: n must be >= 0, got {n}")
        margin = self.query_margin if margin is None else float(margin)
        out: list[np.ndarray] = []
        have, drawn = 0, 0
        batch = max(64, 2 * n)
        while have < n:
            x = rng.uniform(self.low, self.high, size=(batch, 2))
            ok = x[self.is_free(x, margin)]
            out.append(ok)
            have += len(ok)
            drawn += batch
            if have == 0 and drawn >= 100_000:
                raise InfeasibleError(
                    f"task {self.name!r}: no free point with clearance >= {margin} "
                    f"in {drawn} uniform draws from the region"
                )
        return np.concatenate(out)[:n] if out else np.zeros((0, 2))


def _points(x: Any) -> tuple[np.ndarray, bool]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1 and arr.shape == (2,):
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == 2:
        return arr, False
    raise InvalidInputError(f"expected points of shape (N, 2) or (2,), got {arr.shape}")

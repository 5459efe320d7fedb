"""The 2D point-reaching task: a region, a goal and axis-aligned rectangular obstacles.

A task is read from a TOML table (see ``robot/tasks/reach2d.toml``)::

    name = "reach2d"
    kind = "point2d"
    dt = 0.05
    [region]
    low  = [-1.0, -1.0]
    high = [ 1.0,  1.0]
    [goal]
    position  = [0.8, 0.0]
    tolerance = 0.05
    [[obstacles]]
    center    = [0.0, 0.3]
    half_size = [0.1, 0.3]
    [demonstrations]         # optional: a task for recorded demonstrations only has none
    starts = [[-0.9, 0.8], [-0.9, -0.8]]
    # optional tables, with their defaults:
    [teacher]
    margin = 0.05            # obstacle inflation used by the teacher's planner
    speed = 0.5              # cruise speed of the teacher's velocity command
    noise = 0.0              # std of Gaussian noise added to the teacher's command
    approach_radius = 0.2    # the command slows down linearly inside this distance
    max_time = 60.0          # seconds a demonstration may take (checked at load for every start)
    [rollout]
    max_time = 10.0          # seconds before a rollout is declared a timeout
    max_speed = 1.0          # per-axis actuator limit |u_i| <= max_speed
    [query]
    margin = 0.05            # clearance a query must keep from the obstacles (default: teacher.margin,
                             # so that the teacher's first step from a query is not straight away from a wall)
    [held_out]
    n = 50
    seed = 0
    min_goal_distance = 0.3
    [dynamics]               # the point's nominal dynamics: what the planning model assumes
    servo_rate = 100.0       # k_v / m, 1/s: the velocity follows the command with time constant 1/servo_rate
    [simulator]              # the simulated world where it differs from [dynamics] (a mismatched evaluator)
    servo_rate = 100.0       # default: dynamics.servo_rate
    actuator_gain = 1.0      # the actuators realise actuator_gain x the (clipped) command
    actuation_noise = 0.0    # std of the Gaussian noise added to each realised command, x rollout.max_speed

Only ``name``, ``kind``, ``dt``, ``[region]`` and ``[goal]`` are required: a task
for a teaching session (recorded demonstrations, :mod:`robot.session`) needs nothing
else. ``[demonstrations] starts`` are where the simulated teacher demonstrates first;
a simulated run without them stops with a :class:`TaskError`
(:meth:`robot.point2d.world.Point2DWorld.initial_starts`).

Unknown keys are rejected. Every validation error is a :class:`TaskError`
that names the offending key.
"""

from __future__ import annotations

import functools

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from models.errors import InfeasibleError, InvalidInputError, TaskError
from robot.tasks.parsing import TableParser

__all__ = [
    "box_signed_distance",
    "Rectangle",
    "Region",
    "TeacherConfig",
    "RolloutConfig",
    "HeldOutConfig",
    "DynamicsConfig",
    "SimulatorConfig",
    "Point2DTask",
]

_Vec2 = tuple[float, float]


# ----------------------------------------------------------------------------- geometry


def box_signed_distance(x: np.ndarray, centers: np.ndarray, half_sizes: np.ndarray) -> np.ndarray:
    r"""Exact Euclidean signed distance of points to axis-aligned boxes, negative inside.

    With :math:`q = |x - c| - h` (componentwise),

    .. math::
        d(x) = \lVert \max(q, 0) \rVert_2 + \min(\max(q_x, q_y), 0).

    Args:
        x: ``(N, 2)`` points.
        centers, half_sizes: ``(M, 2)`` the boxes.

    Returns:
        ``(N, M)`` signed distances.
    """
    q = np.abs(np.asarray(x)[:, None, :] - centers) - half_sizes
    qx, qy = q[..., 0], q[..., 1]
    ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
    return np.sqrt(ox * ox + oy * oy) + np.minimum(np.maximum(qx, qy), 0.0)


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned rectangle ``{x : |x - c|_i <= h_i}``.

    Attributes:
        center: ``c``, the centre.
        half_size: ``h``, positive half extents along x and y.
    """

    center: _Vec2
    half_size: _Vec2

    def signed_distance(self, x: np.ndarray) -> np.ndarray:
        """Exact Euclidean signed distance, negative inside (:func:`box_signed_distance`).

        Args:
            x: ``(N, 2)`` points.

        Returns:
            ``(N,)`` signed distances.
        """
        return box_signed_distance(x, np.asarray([self.center]), np.asarray([self.half_size]))[:, 0]

    def inflated(self, margin: float) -> Rectangle:
        """The rectangle grown by ``margin`` on every side (a box, not a rounded box)."""
        h = self.half_size
        return Rectangle(self.center, (h[0] + margin, h[1] + margin))

    def corners(self) -> np.ndarray:
        """``(4, 2)`` corners, counter-clockwise from the lower left."""
        c, h = np.asarray(self.center), np.asarray(self.half_size)
        return c + h * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


@dataclass(frozen=True)
class Region:
    """The box ``[low, high]`` where the policy must generalise (also the query space)."""

    low: _Vec2
    high: _Vec2

    def contains(self, x: np.ndarray) -> np.ndarray:
        """``(N,)`` mask of the points of ``x`` ``(N, 2)`` inside the closed box."""
        return np.all((x >= np.asarray(self.low)) & (x <= np.asarray(self.high)), axis=-1)

    @property
    def area(self) -> float:
        return float(np.prod(np.subtract(self.high, self.low)))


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

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> Point2DTask:
        """Validate a parsed TOML table and build the task.

        Args:
            data: the parsed table (see the module docstring for the schema).
            source: a file name or description used in error messages.

        Raises:
            TaskError: a key is unknown, missing, of the wrong type or length,
                non-finite, or the geometry is inconsistent (goal or start
                inside an obstacle or outside the region, ``low >= high`` ...).
        """
        return _Parser(source).task(data)

    def to_dict(self) -> dict:
        """The TOML-shaped table; ``Point2DTask.from_dict(t.to_dict()) == t``.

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


# ----------------------------------------------------------------------------- parsing


_TOP_KEYS = {"name", "kind", "dt", "region", "goal", "obstacles", "demonstrations",
             "teacher", "rollout", "query", "held_out", "dynamics", "simulator"}


class _Parser(TableParser):
    """Validates a TOML table; every error names ``source`` and the offending key."""

    def vec2(self, value: Any, key: str, *, positive: bool = False) -> _Vec2:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise self.fail(f"{key} must be a list of 2 numbers, got {value!r}")
        a, b = (self.number(v, f"{key}[{i}]", positive=positive) for i, v in enumerate(value))
        return (a, b)

    def task(self, data: dict) -> Point2DTask:
        data = self.table(data, "", _TOP_KEYS, {"kind", "dt", "region", "goal"})
        if data["kind"] != Point2DTask.kind:
            raise self.fail(f"kind must be {Point2DTask.kind!r}, got {data['kind']!r}")
        name = self.task_name(data)
        dt = self.number(data["dt"], "dt", positive=True)

        region = self.region(data["region"])
        teacher = self.teacher(data.get("teacher", {}))
        rollout = self.rollout(data.get("rollout", {}), dt)
        for key, seconds in (("teacher.max_time", teacher.max_time), ("rollout.max_time", rollout.max_time)):
            self.bounded_steps(key, seconds, dt)
        query_margin = self.number(
            self.table(data.get("query", {}), "query", {"margin"}, set()).get("margin", teacher.margin),
            "query.margin", nonneg=True)
        held_out = self.held_out(data.get("held_out", {}))

        obstacles = self.obstacles(data.get("obstacles", []))
        self.check_free_space(region, obstacles, query_margin)
        goal, tol = self.goal(data["goal"], region, obstacles, teacher.margin)
        starts = (self.starts(data["demonstrations"], region, obstacles, teacher.margin)
                  if "demonstrations" in data else ())

        dynamics, simulator = self.dynamics(data.get("dynamics", {}), dt), self.simulator(data.get("simulator", {}), dt)
        return Point2DTask(
            name=name, dt=dt, region=region, goal=goal, goal_tolerance=tol,
            obstacles=obstacles, demonstration_starts=starts, teacher=teacher,
            rollout=rollout, query_margin=query_margin, held_out=held_out, dynamics=dynamics,
            simulator=simulator, source=self.source,
        )

    #: Largest servo rate, 1/s: a time constant below 0.1 ms is no velocity servo a physics step resolves.
    MAX_SERVO_RATE = 1e4

    def servo_rate(self, value: Any, key: str) -> float:
        rate = self.number(value, key, positive=True)
        if rate > self.MAX_SERVO_RATE:
            raise self.fail(f"{key} = {rate} must be <= {self.MAX_SERVO_RATE:g} (1/s)")
        return rate

    def dynamics(self, data: Any, dt: float) -> DynamicsConfig:
        t = self.table(data, "dynamics", {"servo_rate"}, set())
        return DynamicsConfig(servo_rate=self.servo_rate(t.get("servo_rate", DynamicsConfig.servo_rate),
                                                         "dynamics.servo_rate"))

    #: Largest actuation noise, a fraction of the speed limit: a noise whose std exceeds the actuators'
    #: whole range leaves no command to follow.
    MAX_ACTUATION_NOISE = 1.0

    def simulator(self, data: Any, dt: float) -> SimulatorConfig:
        t = self.table(data, "simulator", {"servo_rate", "actuator_gain", "actuation_noise"}, set())
        rate = t.get("servo_rate")
        noise = self.number(t.get("actuation_noise", 0.0), "simulator.actuation_noise", nonneg=True)
        if noise > self.MAX_ACTUATION_NOISE:
            raise self.fail(f"simulator.actuation_noise = {noise} must be <= {self.MAX_ACTUATION_NOISE:g} "
                            f"(a fraction of rollout.max_speed)")
        return SimulatorConfig(
            servo_rate=None if rate is None else self.servo_rate(rate, "simulator.servo_rate"),
            actuator_gain=self.number(t.get("actuator_gain", 1.0), "simulator.actuator_gain", positive=True),
            actuation_noise=noise)

    def region(self, data: Any) -> Region:
        t = self.table(data, "region", {"low", "high"}, {"low", "high"})
        low, high = self.vec2(t["low"], "region.low"), self.vec2(t["high"], "region.high")
        for i in range(2):
            if low[i] >= high[i]:
                raise self.fail(
                    f"region.low[{i}] = {low[i]} must be < region.high[{i}] = {high[i]}")
        return Region(low, high)

    def teacher(self, data: Any) -> TeacherConfig:
        t = self.table(data, "teacher", {"margin", "speed", "noise", "approach_radius", "max_time"}, set())
        d = TeacherConfig()
        return TeacherConfig(
            margin=self.number(t.get("margin", d.margin), "teacher.margin", nonneg=True),
            speed=self.number(t.get("speed", d.speed), "teacher.speed", positive=True),
            noise=self.number(t.get("noise", d.noise), "teacher.noise", nonneg=True),
            approach_radius=self.number(t.get("approach_radius", d.approach_radius),
                                        "teacher.approach_radius", positive=True),
            max_time=self.number(t.get("max_time", d.max_time), "teacher.max_time", positive=True),
        )

    def rollout(self, data: Any, dt: float) -> RolloutConfig:
        t = self.table(data, "rollout", {"max_time", "max_speed"}, set())
        d = RolloutConfig()
        max_time = self.number(t.get("max_time", d.max_time), "rollout.max_time", positive=True)
        if max_time < dt:
            raise self.fail(f"rollout.max_time = {max_time} must be >= dt = {dt}")
        return RolloutConfig(
            max_time=max_time,
            max_speed=self.number(t.get("max_speed", d.max_speed), "rollout.max_speed",
                                  positive=True),
        )

    def held_out(self, data: Any) -> HeldOutConfig:
        t = self.table(data, "held_out", {"n", "seed", "min_goal_distance"}, set())
        d = HeldOutConfig()
        return HeldOutConfig(
            n=self.integer(t.get("n", d.n), "held_out.n", minimum=1, maximum=10_000),
            seed=self.integer(t.get("seed", d.seed), "held_out.seed", minimum=0),
            min_goal_distance=self.number(t.get("min_goal_distance", d.min_goal_distance),
                                          "held_out.min_goal_distance", nonneg=True),
        )

    def obstacles(self, data: Any) -> tuple[Rectangle, ...]:
        if not isinstance(data, list):
            raise self.fail(f"obstacles must be an array of tables, got {type(data).__name__}")
        out = []
        for j, o in enumerate(data):
            key = f"obstacles[{j}]"
            t = self.table(o, key, {"center", "half_size"}, {"center", "half_size"})
            out.append(Rectangle(self.vec2(t["center"], f"{key}.center"),
                                 self.vec2(t["half_size"], f"{key}.half_size", positive=True)))
        return tuple(out)

    def goal(self, data: Any, region: Region, obstacles: tuple[Rectangle, ...],
             margin: float) -> tuple[_Vec2, float]:
        t = self.table(data, "goal", {"position", "tolerance"}, {"position", "tolerance"})
        pos = self.vec2(t["position"], "goal.position")
        tol = self.number(t["tolerance"], "goal.tolerance", positive=True)
        self.check_point(pos, "goal.position", region, obstacles, margin)
        return pos, tol

    def starts(self, data: Any, region: Region, obstacles: tuple[Rectangle, ...],
               margin: float) -> tuple[_Vec2, ...]:
        t = self.table(data, "demonstrations", {"starts"}, {"starts"})
        raw = t["starts"]
        if not isinstance(raw, list):
            raise self.fail(f"demonstrations.starts must be a list of [x, y], got {raw!r}")
        if not raw:
            raise self.fail("demonstrations.starts is empty; the first policy of a simulated run needs at least "
                            "one start (a task for recorded demonstrations only omits [demonstrations])")
        out = []
        for i, s in enumerate(raw):
            key = f"demonstrations.starts[{i}]"
            p = self.vec2(s, key)
            self.check_point(p, key, region, obstacles, margin)
            out.append(p)
        return tuple(out)

    def check_free_space(self, region: Region, obstacles: tuple[Rectangle, ...], margin: float) -> None:
        """Some point of the region keeps ``query.margin`` from every obstacle (20,000 fixed uniform draws)."""
        x = np.random.default_rng(0).uniform(region.low, region.high, size=(20_000, 2))
        if obstacles:
            d = box_signed_distance(x, np.array([o.center for o in obstacles]), np.array([o.half_size for o in obstacles]))
            if not np.any(d.min(axis=1) >= margin):
                raise self.fail(f"query.margin = {margin} leaves no free space in the region "
                                f"(no point of 20000 uniform draws keeps it from every obstacle)")

    def check_point(self, p: _Vec2, key: str, region: Region,
                    obstacles: tuple[Rectangle, ...], margin: float) -> None:
        x = np.array([p])
        if not region.contains(x)[0]:
            raise self.fail(f"{key} = {list(p)} is outside the region "
                            f"[{list(region.low)}, {list(region.high)}]")
        for j, o in enumerate(obstacles):
            d = float(o.signed_distance(x)[0])
            if d < margin:
                where = "inside" if d < 0 else f"within teacher.margin = {margin} of"
                raise self.fail(
                    f"{key} = {list(p)} is {where} obstacles[{j}] (signed distance {d:.4g})")

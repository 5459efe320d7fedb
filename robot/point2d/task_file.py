"""The 2D point-reaching task file: its schema and its parser (:func:`parse_task`).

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

from typing import Any

import numpy as np

from robot.point2d.geometry import Rectangle, Region
from robot.point2d.task import (DynamicsConfig, HeldOutConfig, Point2DTask, RolloutConfig, SimulatorConfig,
                                TeacherConfig)
from robot.tasks.geometry import box_signed_distance
from robot.tasks.parsing import TableParser

__all__ = ["Point2DParser", "parse_task"]

_Vec2 = tuple[float, float]


def parse_task(data: dict, source: str = "<dict>") -> Point2DTask:
    """Validate a parsed TOML table and build the task.

    Args:
        data: the parsed table (see the module docstring for the schema).
        source: a file name or description used in error messages.

    Raises:
        TaskError: a key is unknown, missing, of the wrong type or length,
            non-finite, or the geometry is inconsistent (goal or start
            inside an obstacle or outside the region, ``low >= high`` ...).
    """
    return Point2DParser(source).task(data)


# ----------------------------------------------------------------------------- parsing


_TOP_KEYS = {"name", "kind", "dt", "region", "goal", "obstacles", "demonstrations",
             "teacher", "rollout", "query", "held_out", "dynamics", "simulator"}


class Point2DParser(TableParser):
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

"""The Panda cup-in-a-box task file: its schema and its parser (:func:`parse_task`).

A task is read from a TOML table (see ``robot/tasks/panda_box.toml``)::

    name = "panda_box"
    kind = "panda"
    dt = 0.05
    [box]                           # a box made of separate wall plates
    position = [0.6, 0.0, 0.44]     # centre of the inner cavity, world frame (m)
    yaw = 0.0                       # rotation about world z (rad)
    inner_size = [0.26, 0.28, 0.32] # cavity extents along local x, y, z (m)
    wall_thickness = 0.02
    open_sides = ["-x", "-y"]       # local faces without a wall ("+z" is the top)
    [[obstacles]]                   # any number of oriented boxes
    name = "table"
    position = [0.3, 0.0, -0.025]   # centre (m)
    size = [1.4, 1.4, 0.05]         # full extents (m)
    yaw = 0.0                       # optional
    [cup]                           # a cylinder rigidly held by the hand
    radius = 0.0375
    height = 0.1
    offset = [0.0, 0.0, 0.105]      # cup centre in the hand frame (m)
    axis = [1.0, 0.0, 0.0]          # cup axis (bottom -> top) in the hand frame
    forward = [0.0, 0.0, 1.0]       # cup frame x-axis in the hand frame (the approach)
    [target]
    position = [0.6, 0.0, 0.355]    # cup centre at the goal, world frame
    yaw = 0.0                       # heading of the cup frame's x-axis at the goal
    configuration = [...]           # optional: a goal q, checked (reaches the target)
    [tolerances]
    tilt = 0.15                     # max angle of the cup axis from vertical (rad)
    position = 0.02                 # goal reached when the cup centre is this close (m)
    collision_margin = 0.01         # clearance every configuration must keep (m)
    [query_region]                  # optional, default = the model's joint limits
    lower = [...]
    upper = [...]
    [rollout]                       # optional
    max_time = 10.0                 # seconds before a rollout is declared a timeout
    [demonstrations]
    starts = [[...7 joints...], ...]
    [policy]                        # optional
    space = "task"                  # "task": p(v | cup pose) through an IK layer; "joint": p(q̇ | q)
    [teacher]                       # optional
    clearance = 0.04                # distance the teacher keeps at its knots (m, >= collision_margin)
    [held_out]                      # optional
    n = 50                          # evaluation starts, drawn from the region of interest
    seed = 1
    [[region_of_interest]]          # optional; one table per box of cup poses
    low  = [x, y, z, yaw]           # (robot.tasks.region_of_interest)
    high = [x, y, z, yaw]

Unknown keys are rejected. Every validation error is a :class:`TaskError`
naming the source and the offending key, e.g.
``"panda_box.toml: demonstrations.starts[3]: in collision between
panda_link5 and box_top (distance -0.004 m < margin 0.01 m)"``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robot.panda.geometry import SIDES, BoxObstacle, CupSpec, CupTarget, OpenBox
from robot.panda.model import load_panda
from robot.panda.task import CUP_POSE, HELD_OUT_N, HELD_OUT_SEED, POLICY_SPACES, PandaTask, Tolerances
from robot.tasks.parsing import TableParser
from robot.tasks.region_of_interest import parse_region_of_interest

__all__ = ["PandaParser", "parse_task"]


def parse_task(data: dict, source: str = "<dict>") -> PandaTask:
    """Validate a parsed TOML table and build the task.

    Besides types and shapes, checks that the cup fits inside the box at
    the target, and that every start (and the optional goal
    configuration) is within the joint limits and upright within
    ``tolerances.tilt``. That they are also collision-free with
    ``tolerances.collision_margin`` (exact FCL distances) is checked by
    :func:`robot.panda.feasibility.validate_task`, which
    :func:`robot.tasks.load_task` runs after this.

    Args:
        data: the parsed table (see the module docstring for the schema).
        source: a file name or description used in error messages.

    Raises:
        TaskError: a key is unknown, missing, of the wrong type or length,
            non-finite, or a configuration is infeasible (the message
            names the key, the bodies in collision or the violated bound).
    """
    return PandaParser(source).task(data)


# ----------------------------------------------------------------------------- parsing


_TOP_KEYS = {
    "name", "kind", "dt", "box", "obstacles", "cup", "target", "tolerances",
    "query_region", "rollout", "demonstrations", "policy", "teacher", "held_out", "region_of_interest",
}


class PandaParser(TableParser):
    """Validates a TOML table; every error names ``source`` and the offending key."""

    def vector(self, value: Any, key: str, n: int, *, positive: bool = False) -> np.ndarray:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.fail(f"{key} must be a list of {n} numbers, got {value!r}")
        return np.array([self.number(v, f"{key}[{i}]", positive=positive) for i, v in enumerate(value)])

    def unit(self, value: Any, key: str) -> np.ndarray:
        v = self.vector(value, key, 3)
        norm = float(np.linalg.norm(v))
        if norm < 1e-9:
            raise self.fail(f"{key} must be a non-zero vector, got {value!r}")
        return v / norm

    def name(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(f"{key} must be a non-empty string, got {value!r}")
        return value

    # ------------------------------------------------------------------ sections

    def task(self, data: dict) -> PandaTask:
        data = self.table(data, "", _TOP_KEYS, {"dt", "box", "cup", "target", "demonstrations"})
        if data.get("kind", PandaTask.kind) != PandaTask.kind:
            raise self.fail(f"kind must be {PandaTask.kind!r}, got {data['kind']!r}")
        name = self.task_name(data)
        dt = self.number(data["dt"], "dt", positive=True)
        panda = load_panda()

        box = self.box(data["box"])
        obstacles = self.obstacles(data.get("obstacles", []), box)
        cup = self.cup(data["cup"])
        tolerances = self.tolerances(data.get("tolerances", {}))
        target = self.target(data["target"], box, cup)
        lower, upper = self.query_region(data.get("query_region", {}), panda.lower, panda.upper)
        rollout = self.table(data.get("rollout", {}), "rollout", {"max_time"}, set())
        max_time = self.number(rollout.get("max_time", 10.0), "rollout.max_time", positive=True)
        self.bounded_steps("rollout.max_time", max_time, dt)
        starts = self.starts(data["demonstrations"])
        policy = self.table(data.get("policy", {}), "policy", {"space"}, set())
        space = policy.get("space", "joint")
        if space not in POLICY_SPACES:
            raise self.fail(f"policy.space must be one of {', '.join(POLICY_SPACES)}, got {space!r}")
        teacher = self.table(data.get("teacher", {}), "teacher", {"clearance"}, set())
        clearance = None
        if "clearance" in teacher:
            clearance = self.number(teacher["clearance"], "teacher.clearance", positive=True)
            if clearance < tolerances.collision_margin:
                raise self.fail(f"teacher.clearance = {clearance} must be >= tolerances.collision_margin "
                                f"= {tolerances.collision_margin}")
        held = self.table(data.get("held_out", {}), "held_out", {"n", "seed"}, set())
        region = None
        if "region_of_interest" in data:
            region = parse_region_of_interest(self, data["region_of_interest"], CUP_POSE)

        task = PandaTask(
            name=name, dt=dt, box=box, obstacles=obstacles, cup=cup, target=target,
            tolerances=tolerances, query_lower=lower, query_upper=upper,
            demonstration_starts=starts, max_time=max_time, policy_space=space,
            region_of_interest=region,
            held_out_n=self.integer(held.get("n", HELD_OUT_N), "held_out.n", minimum=1),
            held_out_seed=self.integer(held.get("seed", HELD_OUT_SEED), "held_out.seed", minimum=0),
            teacher_clearance=clearance, source=self.source,
        )
        self.feasibility(task)
        return task

    def box(self, data: Any) -> OpenBox:
        keys = {"position", "yaw", "inner_size", "wall_thickness", "open_sides"}
        t = self.table(data, "box", keys, {"position", "inner_size", "wall_thickness"})
        sides = t.get("open_sides", [])
        if not isinstance(sides, list) or not all(isinstance(s, str) for s in sides):
            raise self.fail(f"box.open_sides must be a list of strings, got {sides!r}")
        for i, s in enumerate(sides):
            if s not in SIDES:
                raise self.fail(f"box.open_sides[{i}] = {s!r} is not one of {', '.join(SIDES)}")
        if len(set(sides)) != len(sides):
            raise self.fail(f"box.open_sides has duplicates: {sides!r}")
        return OpenBox(
            position=self.vector(t["position"], "box.position", 3),
            yaw=self.number(t.get("yaw", 0.0), "box.yaw"),
            inner_size=self.vector(t["inner_size"], "box.inner_size", 3, positive=True),
            wall_thickness=self.number(t["wall_thickness"], "box.wall_thickness", positive=True),
            open_sides=tuple(sides),
        )

    def obstacles(self, data: Any, box: OpenBox) -> tuple[BoxObstacle, ...]:
        if not isinstance(data, list):
            raise self.fail(f"obstacles must be an array of tables, got {type(data).__name__}")
        out: list[BoxObstacle] = []
        reserved = set(SIDES.values()) | {"cup"}
        seen: set[str] = set()
        for i, item in enumerate(data):
            key = f"obstacles[{i}]"
            t = self.table(item, key, {"name", "position", "size", "yaw"}, {"name", "position", "size"})
            name = self.name(t["name"], f"{key}.name")
            if name in reserved or name.startswith("panda_"):
                raise self.fail(f"{key}.name = {name!r} is reserved (box walls, the cup, robot links)")
            if name in seen:
                raise self.fail(f"{key}.name = {name!r} is used twice")
            seen.add(name)
            out.append(
                BoxObstacle(
                    name,
                    self.vector(t["position"], f"{key}.position", 3),
                    self.vector(t["size"], f"{key}.size", 3, positive=True),
                    self.number(t.get("yaw", 0.0), f"{key}.yaw"),
                )
            )
        return tuple(out)

    def cup(self, data: Any) -> CupSpec:
        keys = {"radius", "height", "offset", "axis", "forward"}
        t = self.table(data, "cup", keys, keys)
        axis = self.unit(t["axis"], "cup.axis")
        forward = self.unit(t["forward"], "cup.forward")
        if abs(float(axis @ forward)) > 1e-6:
            raise self.fail(f"cup.forward {t['forward']} must be orthogonal to cup.axis {t['axis']}")
        return CupSpec(
            radius=self.number(t["radius"], "cup.radius", positive=True),
            height=self.number(t["height"], "cup.height", positive=True),
            offset=self.vector(t["offset"], "cup.offset", 3),
            axis=axis,
            forward=forward,
        )

    def tolerances(self, data: Any) -> Tolerances:
        t = self.table(data, "tolerances", {"tilt", "position", "collision_margin"}, set())
        d = Tolerances()
        tol = Tolerances(
            tilt=self.number(t.get("tilt", d.tilt), "tolerances.tilt", positive=True),
            position=self.number(t.get("position", d.position), "tolerances.position", positive=True),
            collision_margin=self.number(
                t.get("collision_margin", d.collision_margin), "tolerances.collision_margin", nonneg=True
            ),
        )
        if tol.tilt >= math.pi / 2:
            raise self.fail(f"tolerances.tilt must be < pi/2, got {tol.tilt}")
        return tol

    def target(self, data: Any, box: OpenBox, cup: CupSpec) -> CupTarget:
        t = self.table(data, "target", {"position", "yaw", "configuration"}, {"position"})
        position = self.vector(t["position"], "target.position", 3)
        local = box.to_local(position)
        half = box.inner_size / 2
        if np.any(np.abs(local[:2]) + cup.radius > half[:2]) or abs(local[2]) + cup.height / 2 > half[2]:
            raise self.fail(
                f"target.position {position.tolist()}: the upright cup (radius {cup.radius}, "
                f"height {cup.height}) does not fit inside the box cavity"
            )
        q = t.get("configuration")
        return CupTarget(
            position=position,
            yaw=self.number(t.get("yaw", 0.0), "target.yaw"),
            configuration=None if q is None else self.vector(q, "target.configuration", 7),
        )

    def query_region(self, data: Any, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = self.table(data, "query_region", {"lower", "upper"}, set())
        lower = self.vector(t["lower"], "query_region.lower", 7) if "lower" in t else lo.copy()
        upper = self.vector(t["upper"], "query_region.upper", 7) if "upper" in t else hi.copy()
        for j in range(7):
            if not lo[j] - 1e-12 <= lower[j] < upper[j] <= hi[j] + 1e-12:
                raise self.fail(
                    f"query_region: joint {j} range [{lower[j]}, {upper[j]}] must be non-empty "
                    f"and inside the joint limits [{lo[j]}, {hi[j]}]"
                )
        return lower, upper

    def starts(self, data: Any) -> np.ndarray:
        t = self.table(data, "demonstrations", {"starts"}, {"starts"})
        starts = t["starts"]
        if not isinstance(starts, list) or not starts:
            raise self.fail("demonstrations.starts must be a non-empty list of configurations")
        return np.array([self.vector(s, f"demonstrations.starts[{i}]", 7) for i, s in enumerate(starts)])

    def feasibility(self, task: PandaTask) -> None:
        """Joint limits and tilt of every start and of the goal configuration, and where the latter puts the cup.

        Collisions are checked by the kind's load-time hook,
        :func:`robot.panda.feasibility.validate_task`.
        """
        for i, q in enumerate(task.demonstration_starts):
            reason = task.configuration_violation(q)
            if reason is not None:
                raise self.fail(f"demonstrations.starts[{i}]: {reason}")
        q = task.target.configuration
        if q is not None:
            reason = task.configuration_violation(q)
            if reason is not None:
                raise self.fail(f"target.configuration: {reason}")
            err = float(np.linalg.norm(task.cup_pose(q)[0] - task.target.position))
            if err > task.tolerances.position:
                raise self.fail(
                    f"target.configuration puts the cup {err:.4f} m from target.position "
                    f"(tolerance {task.tolerances.position} m)"
                )

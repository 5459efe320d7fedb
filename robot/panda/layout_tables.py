"""The pieces a Panda layout's task file is built from: the cavity, the region bands beside the box's open
sides (:func:`region_boxes`), the obstacles, the task table and its TOML text, and the initial starts by
upright IK (:func:`initial_starts`); :mod:`robot.panda.layouts` draws them from a seed."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.errors import ActiveBGMMError
from robot.errors import TaskError

__all__ = ["CAVITY", "GENERATED", "N_STARTS", "PEDESTAL", "SIDE_CANDIDATES", "WALL", "WIDE", "RegionRule",
           "base_obstacles", "initial_starts", "near_part", "region_boxes", "task_table", "to_toml"]

#: Cavity extents along the box's local x, y, z (m) and the wall thickness (m): those of ``panda_box``.
CAVITY = (0.26, 0.28, 0.32)
WALL = 0.02
#: Sides that may be open, in the box frame: the front (``-x``) and the robot's right (``-y``).
SIDE_CANDIDATES = ("-x", "-y")
#: Footprint of the pedestal carrying the box (m, square, under the cavity centre).
PEDESTAL = 0.16
#: Initial demonstrations of a generated layout.
N_STARTS = 11
#: Where the cup can be (m, world x and y): the table in front of and right of the robot.
WORKSPACE = ((0.15, -0.65), (0.85, 0.50))
#: Widest slice of a region band turned from the world axes (m): its bounding box strays at most
#: ``SLICE · sin(yaw)`` from the band.
SLICE = 0.15
#: A region box narrower than this in x or y (m, after the clipping) is dropped.
MIN_WIDTH = 0.05
#: The largest heading of a region box (rad): the task-space IK layer does not wrap ψ at ±π.
MAX_HEADING = math.pi - 0.3

_CUP = {"radius": 0.0375, "height": 0.10, "offset": [0.0, 0.0, 0.105], "axis": [1.0, 0.0, 0.0],
        "forward": [0.0, 0.0, 1.0]}
_SIDE_AXIS = {"-x": 0, "-y": 1}


@dataclass(frozen=True)
class RegionRule:
    """How the region of interest sits around the box: one world-aligned box of cup poses per open side.

    Attributes:
        gap: the region's near edge leaves this much between the cup's surface and the outer face of
            the side's wall (m): a start with its cup outside the box.
        depth: the region's extent away from the face (m).
        overhang: the region's extent along the face past each edge of the cavity (m).
        z_above: the cup's centre from ``h/2 + 1 cm`` above the cavity floor (the cup resting 1 cm
            above it) to ``h/2 + z_above`` above the cavity top (m).
        yaw_below, yaw_above: the headings, from the front entry's ``yaw − yaw_below`` to the right
            entry's ``yaw + π/2 + yaw_above`` (rad): approaches the arm must turn the cup for.
        sides: the sides with a band (of :data:`SIDE_CANDIDATES`, open or closed); ``None``: the open ones.
    """

    gap: float
    depth: float
    overhang: float
    z_above: float
    yaw_below: float
    yaw_above: float
    sides: tuple[str, ...] | None = None


#: The generated layouts' region: a 25 cm deep band round each open side (the ``panda_box`` region's
#: proportions).
GENERATED = RegionRule(gap=0.05, depth=0.25, overhang=0.12, z_above=0.01, yaw_below=0.5, yaw_above=0.05)
#: The ``panda_wide`` region: 35 cm bands in front of the box and beside its right side (open or not),
#: reaching 20 cm past the faces' edges, up to 10 cm above the box, with headings 0.8 rad beyond the
#: front entry's and 0.3 rad beyond the right entry's.
WIDE = RegionRule(gap=0.05, depth=0.35, overhang=0.20, z_above=0.10, yaw_below=0.8, yaw_above=0.3,
                  sides=("-x", "-y"))


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _side_frame(box, side: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``(outward normal n, tangent t, half extent along n, half extent along t)`` of a side face (xy)."""
    R = _rot(box.yaw)
    axis = _SIDE_AXIS[side]
    half = np.asarray(box.inner_size[:2]) / 2
    return -R[:, axis], R[:, 1 - axis], float(half[axis]), float(half[1 - axis])


def region_boxes(box, cup, rule: RegionRule, sides=None) -> list[dict]:
    """The region of interest of ``rule`` round ``box``: ``[{"name", "low", "high"}]`` in ``(x, y, z, ψ)``.

    For each side ``s`` (``sides``, else ``rule.sides``, else the box's open sides; of
    :data:`SIDE_CANDIDATES`) with outward normal ``n`` and tangent ``t``,
    the band ``near ≤ (p − c)·n ≤ near + depth``, ``|(p − c)·t| ≤ h_t + overhang`` (``near = h_n + wall
    + r + gap``, ``c`` the cavity centre, ``h`` the cavity's half extents) is covered by world-aligned
    boxes: the band is cut along ``t`` into slices no wider than :data:`SLICE` (one slice when the box
    is aligned with the world), each slice's bounding box is moved out along the world axis ``e``
    closest to ``n`` until every point of it is ``near`` beyond the face, cut along the other axis
    to its share of the band (the slices do not overlap), and clipped to :data:`WORKSPACE`. Where two
    sides' boxes overlap, the earlier one ends at the later one's near edge (the draws are uniform on
    the union); boxes narrower than :data:`MIN_WIDTH` are dropped. Heights and headings: :class:`RegionRule`.
    """
    sides = sides if sides is not None else rule.sides if rule.sides is not None else box.open_sides
    sides = [s for s in sides if s in _SIDE_AXIS]
    c = np.asarray(box.position[:2], dtype=float)
    floor = float(box.position[2] - box.inner_size[2] / 2)
    top = float(box.position[2] + box.inner_size[2] / 2)
    z = (floor + cup.height / 2 + 0.01, top + cup.height / 2 + rule.z_above)
    yaw = (max(box.yaw - rule.yaw_below, -MAX_HEADING), min(box.yaw + math.pi / 2 + rule.yaw_above, MAX_HEADING))
    out: list[tuple[np.ndarray, np.ndarray, str]] = []
    for side in sides:
        n, t, hn, ht = _side_frame(box, side)
        near = hn + box.wall_thickness + cup.radius + rule.gap
        e, k = int(np.argmax(np.abs(n))), int(np.argmin(np.abs(n)))
        span = 2 * (ht + rule.overhang)
        aligned = abs(n[k]) < 1e-9
        m = 1 if aligned else max(1, math.ceil(span / SLICE - 1e-9))
        w = span / m
        mine = []
        for j in range(m):
            b0 = -ht - rule.overhang + j * w
            corners = np.array([c + a * n + b * t for a in (near, near + rule.depth) for b in (b0, b0 + w)])
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            deficit = near - float(np.sum(np.where(n > 0, lo - c, hi - c) * n))
            shift = math.copysign(max(deficit, 0.0) / abs(n[e]), n[e])
            lo[e] += shift
            hi[e] += shift
            if not aligned:
                mid = float((c + (near + rule.depth / 2) * n + (b0 + w / 2) * t)[k])
                lo[k], hi[k] = mid - w * abs(t[k]) / 2, mid + w * abs(t[k]) / 2
            mine.append((np.maximum(lo, WORKSPACE[0]), np.minimum(hi, WORKSPACE[1])))
        for olo, ohi, _ in out:  # an earlier side's box overlapping one of these ends at its near edge
            for lo, hi in mine:
                if all(lo[i] < ohi[i] and olo[i] < hi[i] for i in range(2)):
                    if n[e] > 0:
                        ohi[e] = min(ohi[e], lo[e])
                    else:
                        olo[e] = max(olo[e], hi[e])
        out += [(lo, hi, side) for lo, hi in mine]
    boxes = []
    for lo, hi, side in out:
        if np.all(hi - lo >= MIN_WIDTH):
            boxes.append({"name": f"beside the {side} side",
                          "low": [*np.round(lo, 4).tolist(), round(z[0], 4), round(yaw[0], 4)],
                          "high": [*np.round(hi, 4).tolist(), round(z[1], 4), round(yaw[1], 4)]})
    return boxes


# ----------------------------------------------------------------------------- task tables


def _box_table(position, yaw: float, sides) -> dict:
    return {"position": [round(float(v), 4) for v in position], "yaw": round(float(yaw), 4),
            "inner_size": list(CAVITY), "wall_thickness": WALL, "open_sides": list(sides)}


def _obstacle(name: str, position, size, yaw: float = 0.0) -> dict:
    return {"name": name, "position": [round(float(v), 4) for v in position],
            "size": [round(float(v), 4) for v in size], "yaw": round(float(yaw), 4)}


def base_obstacles(box: dict) -> list[dict]:
    """The table (1.5 × 1.6 m, its top at z = 0) and the pedestal under the box's floor plate."""
    floor = box["position"][2] - CAVITY[2] / 2 - WALL
    return [_obstacle("table", [0.35, 0.0, -0.025], [1.5, 1.6, 0.05]),
            _obstacle("pedestal", [*box["position"][:2], floor / 2], [PEDESTAL, PEDESTAL, floor], box["yaw"])]


def task_table(name: str, box: dict, obstacles: list[dict], region: list[dict], starts, goal=None,
               held_out: tuple[int, int] = (30, 1)) -> dict:
    """The task table of a layout (``robot.panda.task_file``'s schema) with ``panda_box``'s cup and tolerances.

    The target: the cup centre on the cavity's axis 2.5 cm above its floor, heading ``yaw + π/2`` when the
    right side ``-y`` is open (the hand beside the cup on that side, as on ``panda_box``), else ``yaw``
    (the hand in front of the cup, entering the front straight).
    """
    p = box["position"]
    heading = box["yaw"] + (math.pi / 2 if "-y" in box["open_sides"] else 0.0)
    target = {"position": [p[0], p[1], round(p[2] - CAVITY[2] / 2 + 0.025 + _CUP["height"] / 2, 4)],
              "yaw": round(heading, 6)}
    if goal is not None:
        target["configuration"] = [round(float(v), 6) for v in goal]
    return {"name": name, "kind": "panda", "dt": 0.05, "box": box, "obstacles": obstacles, "cup": dict(_CUP),
            "target": target, "tolerances": {"tilt": 0.15, "position": 0.02, "collision_margin": 0.01},
            "rollout": {"max_time": 10.0},
            "demonstrations": {"starts": [[round(float(v), 6) for v in q] for q in starts]},
            "policy": {"space": "task"}, "held_out": {"n": held_out[0], "seed": held_out[1]},
            "region_of_interest": region}


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def to_toml(data: dict, header: str = "") -> str:
    """A task table as TOML text (scalars first, then tables, then arrays of tables), after ``header``'s comments."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()] + ([""] if header else [])
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) and not _is_tables(v)}
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"]
            for kk, vv in v.items():
                if kk == "starts":
                    lines.append("starts = [")
                    lines += [f"    {_toml_value(q)}," for q in vv]
                    lines.append("]")
                else:
                    lines.append(f"{kk} = {_toml_value(vv)}")
        elif _is_tables(v):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def _is_tables(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


# ----------------------------------------------------------------------------- starts


def _seed_starts(bearing: float) -> np.ndarray:
    """IK seeds: ``panda_box``'s starts turned about the base by ``bearing`` (joint 1), clipped to its limits."""
    from robot.panda.model import load_panda
    from robot.tasks import load_task

    q = np.array(load_task("panda_box").starts, dtype=float)
    q[:, 0] += bearing
    panda = load_panda()
    return np.clip(q, panda.lower + 0.1, panda.upper - 0.1)


def initial_starts(data: dict, part: dict, rng: np.random.Generator, n: int = N_STARTS,
                   max_poses: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """``n`` starts with the cup in the region box ``part`` the teacher demonstrates from, and the goal.

    The cup poses are drawn uniformly in ``part``; each is solved by the upright IK of the region
    starts (:class:`robot.panda.starts.UprightStartSolver`) seeded from ``data``'s starts (the cup's
    position is a constraint of that IK, its heading the objective: the arm turns the cup as near the
    drawn heading as its limits and clearances allow), and kept when
    the teacher (of a task with those starts as seeds) demonstrates from it. The goal configuration is
    that task's (:func:`robot.panda.teacher.goal_configuration`), to be written into the file.

    Raises:
        TaskError: fewer than ``n`` starts in ``max_poses`` poses, no goal configuration, or an open side
            the teacher cannot plan its insertion through (``"no insertion through <side>"``).
    """
    from robot.panda.feasibility import feasibility_margin
    from robot.panda.model import load_panda
    from robot.panda.rollout import world_for
    from robot.panda.starts import UprightStartSolver
    from robot.panda.task_space import CupFeatures
    from robot.panda.teacher import PandaTeacher
    from robot.panda.insertion import insertion_path
    from robot.panda.task_file import parse_task

    task = parse_task(data, f"{data['name']} (IK seeds)")
    world = world_for(task)
    try:
        teacher = PandaTeacher(task, collision=world)
    except ActiveBGMMError as exc:
        raise TaskError(f"no goal configuration: {exc}") from None
    for side in task.box.open_sides:  # first: a failed insertion is not cached, every demonstration would retry it
        try:
            insertion_path(task, side)
        except ActiveBGMMError:
            raise TaskError(f"no insertion through {side}") from None
    solver = UprightStartSolver(task, lambda q: feasibility_margin(task, world, q),
                                CupFeatures(load_panda(), task.cup.placement))
    lo, hi = np.asarray(part["low"]), np.asarray(part["high"])
    out: list[np.ndarray] = []
    unreachable = failed = 0
    for _ in range(max_poses):
        pose = rng.uniform(lo, hi)
        q = solver.solve(pose[:3], pose[3], rng)
        if q is None:
            unreachable += 1
            continue
        try:
            teacher.demonstrate(q)
        except ActiveBGMMError:
            failed += 1
            continue
        out.append(q)
        if len(out) == n:
            return np.array(out), np.asarray(teacher.goal)
    raise TaskError(f"initial starts: only {len(out)} of {n} in {max_poses} poses of {part['name']!r} "
                    f"({unreachable} unreachable, {failed} the teacher failed from)")


def near_part(region: dict, box, side: str, fraction: float = 0.5) -> dict:
    """The part of a side's region box nearest the box: ``fraction`` of its depth along the side's axis."""
    n, *_ = _side_frame(box, side)
    e = int(np.argmax(np.abs(n)))
    lo, hi = list(region["low"]), list(region["high"])
    if n[e] > 0:
        hi[e] = lo[e] + fraction * (hi[e] - lo[e])
    else:
        lo[e] = hi[e] - fraction * (hi[e] - lo[e])
    return {"name": f"{region['name']} (near part)", "low": lo, "high": hi}

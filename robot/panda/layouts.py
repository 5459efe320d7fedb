"""Generated Panda layouts: a box pose, obstacles and a region of interest drawn from a seed.

:func:`generate_layout` draws, from ``seed``, a layout of the cup-in-a-box task
(:mod:`robot.tasks.panda`) by the rules below, each stated in metres and
radians relative to the robot base (``panda_link0``, z up, the table top at
``z = 0``) and to the arm's reach:

* **Box.** The cavity centre at horizontal distance :data:`BOX_DISTANCE` from
  the base and bearing :data:`BOX_BEARING` (negative: to the robot's right),
  its floor at height :data:`BOX_FLOOR`; the cavity :data:`CAVITY` with walls
  :data:`WALL`. Its yaw is the bearing plus :data:`BOX_YAW_OFFSET`, so that
  the ``-x`` face looks at the robot.
* **Open sides.** Each of :data:`SIDE_CANDIDATES` is open with probability
  1/2 (at least one). ``+y``, the face to the robot's left, stays closed:
  entering it needs joint 7 beyond its limits (the comment of
  ``robot/tasks/panda_box.toml``); an open side the teacher cannot plan the
  insertion through is a rejection (``"no insertion through <side>"``).
* **Goal.** The cup centre 2.5 cm above the cavity floor on the cavity's
  axis, heading ``yaw + π/2`` when ``-y`` is open (entering the ``-y`` side
  straight, the ``-x`` side diagonally, as on ``panda_box``), else ``yaw``.
* **Region of interest.** A band of cup poses beside each open side (world-aligned
  boxes), :func:`region_boxes` with the rule :data:`GENERATED`.
* **Obstacles.** The table and the box's pedestal; a post (:data:`POST`)
  standing in one open side's region; with probability 1/2 a low wall
  segment (:data:`WALL_SEGMENT`) across the far part of a side's region; with
  probability 1/2 a shelf plate (:data:`SHELF`) above part of a region.
* **Initial demonstrations.** :data:`N_STARTS` starts by upright IK
  (:func:`initial_starts`) with the cup in the near half of the region's first
  box (:func:`near_part`; one part of the region only), each one the teacher
  demonstrates from.

The layout is kept when its task file loads (every load-time check of
:func:`robot.tasks.load_task`) and passes :func:`robot.panda.teachable.check_teachable`;
otherwise it is redrawn from the derived seed ``(seed, attempt)`` and the reason
counted (:class:`Layout.rejections`).

The same :func:`region_boxes` with the rule :data:`WIDE` gives the region of
the built-in ``panda_wide`` task.

CLI: ``python -m robot.panda.layouts --seeds 0-4 --out DIR`` writes ``DIR/layout_<seed>.toml``
and prints each seed's attempts and rejection reasons.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from models.errors import ActiveBGMMError, TaskError

__all__ = [
    "GENERATED", "WIDE", "Layout", "RegionRule", "base_obstacles", "draw_layout", "generate_layout",
    "initial_starts", "near_part", "region_boxes", "task_table", "to_toml",
]

#: Horizontal distance from the base to the cavity centre (m): the Panda reaches ~0.85 m from its
#: shoulder; a cavity 0.50–0.65 m out leaves the bands beside its faces mostly within reach.
BOX_DISTANCE = (0.50, 0.65)
#: Bearing of the cavity centre from the base's x-axis (rad): ahead and slightly to the right; further
#: right the band beside the right face leaves the arm's reach, further left the ``-y`` approach folds
#: the arm over its base.
BOX_BEARING = (-0.30, 0.20)
#: The box's yaw minus its bearing (rad): the front face turned at most this much from facing the robot.
BOX_YAW_OFFSET = (-0.35, 0.35)
#: Height of the cavity floor above the table (m): the cup's approaches span 0.30–0.75 m, the arm's
#: comfortable heights for an upright side grasp.
BOX_FLOOR = (0.22, 0.32)
#: Cavity extents along the box's local x, y, z (m) and the wall thickness (m): those of ``panda_box``.
CAVITY = (0.26, 0.28, 0.32)
WALL = 0.02
#: Sides that may be open, in the box frame: the front (``-x``) and the robot's right (``-y``).
SIDE_CANDIDATES = ("-x", "-y")
#: Footprint of the pedestal carrying the box (m, square, under the cavity centre).
PEDESTAL = 0.16
#: The post: footprint (m), and its distance beyond the region's near edge as a fraction of the
#: region's depth (a start behind it must go round it).
POST = {"size": 0.06, "depth": (0.35, 0.75)}
#: The wall segment: length along the face (m), its height above the cavity floor (m) and its
#: distance beyond the region's near edge as a fraction of the depth (low starts behind it lift over it).
WALL_SEGMENT = {"length": 0.22, "height": (0.08, 0.14), "depth": (0.55, 0.8), "thickness": 0.02}
#: The shelf plate: footprint (m), its height above the region's top (m) and thickness (m):
#: a start high under it must keep the hand below it.
SHELF = {"size": (0.18, 0.22), "above": (0.02, 0.06), "thickness": 0.02}
#: Initial demonstrations of a generated layout.
N_STARTS = 11
#: Redraws of a seed before :func:`generate_layout` gives up.
MAX_ATTEMPTS = 6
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
    """The task table of a layout (``robot.tasks.panda``'s schema) with ``panda_box``'s cup and tolerances.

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
    from robot.tasks.panda import PandaTask

    from robot.panda.insertion import insertion_path

    task = PandaTask.from_dict(data, f"{data['name']} (IK seeds)")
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


# ----------------------------------------------------------------------------- the generator


@dataclass
class Layout:
    """A generated layout.

    Attributes:
        seed: the seed asked for; ``attempts``: draws made (the last one kept).
        text: the task file; ``task``: it loaded (:func:`robot.tasks.task_from_dict`).
        teachable: the kept draw's :class:`robot.panda.teachable.Teachability`.
        rejections: ``reason -> count`` of the redrawn attempts.
        seconds: wall time.
    """

    seed: int
    attempts: int
    text: str
    task: Any
    teachable: Any
    rejections: Counter = field(default_factory=Counter)
    seconds: float = 0.0


def _uniform(rng: np.random.Generator, bounds) -> float:
    return float(rng.uniform(*bounds))


def draw_layout(rng: np.random.Generator, name: str) -> tuple[dict, str]:
    """One draw of the rules (no starts yet): ``(task table with IK seeds as starts, description)``."""
    d, bearing = _uniform(rng, BOX_DISTANCE), _uniform(rng, BOX_BEARING)
    yaw = bearing + _uniform(rng, BOX_YAW_OFFSET)
    floor = _uniform(rng, BOX_FLOOR)
    sides = [s for s in SIDE_CANDIDATES if rng.random() < 0.5] or [SIDE_CANDIDATES[rng.integers(2)]]
    box = _box_table([d * math.cos(bearing), d * math.sin(bearing), floor + CAVITY[2] / 2], yaw, sides)
    from robot.tasks.panda import OpenBox

    obox = OpenBox(np.array(box["position"]), yaw, np.array(CAVITY), WALL, tuple(sides))
    cup = SimpleNamespace(radius=_CUP["radius"], height=_CUP["height"])
    region = region_boxes(obox, cup, GENERATED, sides)
    obstacles = base_obstacles(box)
    notes = [f"box {d:.2f} m at bearing {bearing:+.2f} rad, yaw {yaw:+.2f} rad, floor {floor:.2f} m, "
             f"open {', '.join(sides)}"]
    if region:
        for kind, p, what in (("post", 1.0, "post in"), ("wall_segment", 0.5, "wall segment in"),
                              ("shelf", 0.5, "shelf over")):
            if rng.random() < p:
                side = sides[int(rng.integers(len(sides)))]
                obstacles.append(_region_obstacle(rng, kind, region[0], obox, side, cup))
                notes.append(f"{what} the {side} region")
    data = task_table(name, box, obstacles, region, _seed_starts(bearing))
    return data, "; ".join(notes)


def _region_side(region: dict) -> str:
    """The side a region box of :func:`region_boxes` lies beside (its name says)."""
    return region["name"].split()[2]


def _region_obstacle(rng, kind: str, region: dict, box, side: str, cup) -> dict:
    """A post, wall segment or shelf in the band beside ``side`` (rules :data:`POST`, :data:`WALL_SEGMENT`,
    :data:`SHELF`; ``region`` gives the band's top)."""
    n, t, hn, ht = _side_frame(box, side)
    c = np.asarray(box.position[:2])
    near = hn + box.wall_thickness + cup.radius + GENERATED.gap
    lateral = rng.uniform(-ht - GENERATED.overhang / 2, ht + GENERATED.overhang / 2)
    floor = float(box.position[2] - box.inner_size[2] / 2)
    z_top = float(region["high"][2])
    if kind == "post":
        xy = c + (near + _uniform(rng, POST["depth"]) * GENERATED.depth) * n + lateral * t
        h = z_top + 0.15
        return _obstacle("post", [*xy, h / 2], [POST["size"], POST["size"], h], box.yaw)
    if kind == "wall_segment":
        xy = c + (near + _uniform(rng, WALL_SEGMENT["depth"]) * GENERATED.depth) * n + lateral * t
        h = floor + _uniform(rng, WALL_SEGMENT["height"])
        size = [WALL_SEGMENT["thickness"], WALL_SEGMENT["length"], h] if _SIDE_AXIS[side] == 0 else \
            [WALL_SEGMENT["length"], WALL_SEGMENT["thickness"], h]
        return _obstacle("wall_segment", [*xy, h / 2], size, box.yaw)
    xy = c + (near + 0.5 * GENERATED.depth) * n + lateral * t
    z = z_top + _uniform(rng, SHELF["above"]) + SHELF["thickness"] / 2
    return _obstacle("shelf", [*xy, z], [*SHELF["size"], SHELF["thickness"]], box.yaw)


def _attempt(seed: int, attempt: int, fraction: float, draws: int):
    """One draw of seed ``seed``'s attempt ``attempt``: ``(text, task, teachability)``; TaskError names the reason."""
    from robot.panda.teachable import check_teachable
    from robot.tasks.loader import task_from_dict
    from robot.tasks.panda import OpenBox

    rng = np.random.default_rng([seed, attempt])
    name = f"panda_layout_{seed}"
    data, notes = draw_layout(rng, name)
    if not data["region_of_interest"]:
        raise TaskError("empty region: the region boxes fall outside the workspace")
    b = data["box"]
    obox = OpenBox(np.array(b["position"]), b["yaw"], np.array(CAVITY), WALL, tuple(b["open_sides"]))
    first = data["region_of_interest"][0]
    part = near_part(first, obox, _region_side(first))
    starts, goal = initial_starts(data, part, rng)
    data = task_table(name, b, data["obstacles"], data["region_of_interest"], starts, goal)
    header = (f"A generated Panda layout: python -m robot.panda.layouts --seeds {seed} (attempt {attempt}).\n"
              f"{notes}.\nRules and constants: robot/panda/layouts.py.")
    text = to_toml(data, header)
    import tomllib

    task = task_from_dict(tomllib.loads(text), f"{name}.toml")
    return text, task, check_teachable(task, fraction, draws)


def _reason(exc: TaskError) -> str:
    """A rejection's reason without its numbers (what is counted)."""
    text = str(exc)
    for key in ("not teachable", "no insertion through -x", "no insertion through -y", "initial starts",
                "no goal configuration", "empty region", "region_of_interest", "demonstrations.starts",
                "target.configuration"):
        if key in text:
            return key
    return text.split(":")[0][:60]


def generate_layout(seed: int, *, fraction: float | None = None, draws: int | None = None,
                    max_attempts: int = MAX_ATTEMPTS) -> Layout:
    """The layout of ``seed``: the first of its draws ``(seed, 0), (seed, 1), …`` that loads and is teachable.

    Args:
        seed: the layout's seed.
        fraction, draws: the teachability check's (default :data:`robot.panda.teachable.TEACHABLE_FRACTION`,
            :data:`~robot.panda.teachable.TEACHABLE_DRAWS`).
        max_attempts: draws before giving up.

    Raises:
        TaskError: no draw of ``max_attempts`` was kept (the message counts the reasons).
    """
    from robot.panda.teachable import TEACHABLE_DRAWS, TEACHABLE_FRACTION

    fraction = TEACHABLE_FRACTION if fraction is None else fraction
    draws = TEACHABLE_DRAWS if draws is None else draws
    t0 = time.perf_counter()
    reasons: Counter = Counter()
    for attempt in range(max_attempts):
        try:
            text, task, teach = _attempt(seed, attempt, fraction, draws)
        except TaskError as exc:
            reasons[_reason(exc)] += 1
            continue
        return Layout(seed, attempt + 1, text, task, teach, reasons, time.perf_counter() - t0)
    raise TaskError(f"layout seed {seed}: no draw kept in {max_attempts} attempts ({dict(reasons)})")


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main(argv=None) -> int:
    """``python -m robot.panda.layouts --seeds 0-4 --out DIR``: write the layouts, print attempts and reasons."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    p = argparse.ArgumentParser(description="Generate Panda cup-in-a-box layouts from seeds.")
    p.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,3,7")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--draws", type=int, default=None, help="region draws of the teachability check")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    total: Counter = Counter()
    kept = first = 0
    seeds = _seeds(args.seeds)
    print("| seed | attempts | teachable | rejections | seconds | file |\n|---|---|---|---|---|---|")
    for seed in seeds:
        try:
            lay = generate_layout(seed, draws=args.draws)
        except TaskError as exc:
            print(f"| {seed} | - | - | {exc} | - | - |", flush=True)
            continue
        path = args.out / f"layout_{seed}.toml"
        path.write_text(lay.text, encoding="utf-8")
        kept += 1
        first += lay.attempts == 1
        total.update(lay.rejections)
        print(f"| {seed} | {lay.attempts} | {lay.teachable.successes}/{lay.teachable.draws} | "
              f"{', '.join(f'{k} {v}' for k, v in lay.rejections.items()) or '-'} | {lay.seconds:.0f} | {path} |",
              flush=True)
    draws = sum(total.values()) + kept
    print(f"\nkept {kept}/{len(seeds)} seeds; draws accepted {kept}/{draws} ({kept / max(draws, 1):.0%}); "
          f"first draw kept {first}/{len(seeds)}; rejections: {dict(total) or 'none'}")
    return 0 if kept == len(seeds) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Generated Panda layouts: a box pose, obstacles and a region of interest drawn from a seed.

:func:`generate_layout` draws, from ``seed``, a layout of the cup-in-a-box task
(:mod:`robot.panda.task`) by the rules below, each stated in metres and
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

from robot.errors import TaskError

from .layout_tables import (CAVITY, GENERATED, N_STARTS, PEDESTAL, SIDE_CANDIDATES, WALL, WIDE, RegionRule, _box_table,
                            _CUP, _obstacle, _seed_starts, _side_frame, _SIDE_AXIS, base_obstacles, initial_starts,
                            near_part, region_boxes, task_table, to_toml)

__all__ = [
    "CAVITY", "GENERATED", "N_STARTS", "PEDESTAL", "SIDE_CANDIDATES", "WALL", "WIDE", "Layout", "RegionRule", "base_obstacles", "draw_layout", "generate_layout",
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
#: The post: footprint (m), and its distance beyond the region's near edge as a fraction of the
#: region's depth (a start behind it must go round it).
POST = {"size": 0.06, "depth": (0.35, 0.75)}
#: The wall segment: length along the face (m), its height above the cavity floor (m) and its
#: distance beyond the region's near edge as a fraction of the depth (low starts behind it lift over it).
WALL_SEGMENT = {"length": 0.22, "height": (0.08, 0.14), "depth": (0.55, 0.8), "thickness": 0.02}
#: The shelf plate: footprint (m), its height above the region's top (m) and thickness (m):
#: a start high under it must keep the hand below it.
SHELF = {"size": (0.18, 0.22), "above": (0.02, 0.06), "thickness": 0.02}
#: Redraws of a seed before :func:`generate_layout` gives up.
MAX_ATTEMPTS = 6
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
    from robot.panda.geometry import OpenBox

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
    from robot.panda.geometry import OpenBox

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

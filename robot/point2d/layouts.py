r"""Random 2D layouts drawn from a seed by stated rules, and checked to be worth learning on.

A layout is a :class:`~robot.point2d.task.Point2DTask` on a given region. Every rule is
stated in units of that region: :math:`E_i` is the region's side along axis ``i`` and
:math:`\ell` its length unit (half its largest side, :attr:`Point2DTask.length_unit`;
docs/math.md, "Units"), so a layout drawn on ``[0, 2]²`` is the one drawn on
``[-1, 1]²`` moved, and on ``[-10, 10]²`` the one drawn on ``[-1, 1]²`` scaled by 10.

**Draw** (:class:`LayoutRules`, the defaults in brackets), from ``np.random.default_rng([seed, k])``
for the ``k``-th draw of a seed:

- ``n`` rectangles, ``n`` uniform in ``{n_obstacles}`` [2, 3, 4]; each centre uniform in the
  middle of the region, ``low_i + b E_i .. high_i - b E_i`` with ``b = center_border`` [0.2];
  each half side uniform in ``half_size`` [0.025, 0.175] ``x E_i``;
- the goal uniform in the region inset by ``goal_border`` [0.1] ``x E_i`` on each side;
  its tolerance ``goal_tolerance`` [0.05] ``x ℓ``;
- ``n_starts`` [2] initial starts uniform in the region inset by ``start_border`` [0.05] ``x E_i``;
- the teacher's margin ``margin`` [0.12] ``x ℓ`` (also the query margin), its speed
  ``teacher_speed`` [0.5] ``x ℓ`` per second and approach radius ``approach_radius`` [0.2] ``x ℓ``;
  the actuators' limit ``max_speed`` [1.0] ``x ℓ`` per second; the held-out starts' distance to
  the goal ``min_goal_distance`` [0.3] ``x ℓ``; ``dt`` [0.05 s] and the time limits the task
  file's defaults;
- every coordinate and length rounded to ``0.001 ℓ`` (the file says what was checked).

**Checks**, in this order; a draw failing one is rejected with that reason and the seed
draws again (``k + 1``), up to ``max_draws`` [200] draws:

``"goal not free"``
    the goal keeps less than ``margin`` from a rectangle;
``"start not free"``
    a start keeps less than ``margin`` from a rectangle, or lies within
    ``min_goal_distance`` of the goal (a demonstration with nothing to show);
``"invalid task"``
    the task file's own load checks fail (:func:`robot.tasks.loader.task_from_dict`; in practice an
    initial start from which no path keeps ``margin``, :func:`robot.point2d.teacher.validate_task`);
``"not teachable"``
    of ``teach_draws`` [20] region-prior draws (:meth:`Point2DTask.sample_free`, uniform on the
    free set the queries come from; generator ``[seed, k, 1]``), the task's own teacher
    (:class:`~robot.point2d.teacher.PointTeacher`, its demonstration tracked in MuJoCo) succeeds from
    fewer than ``min_teachable`` [0.9]: a query there would often ask the impossible;
``"initial demonstration fails"``
    the teacher fails from an initial start;
``"already solved"``
    the policy the loop fits on the initial demonstrations (:class:`planner.loop.ActiveLearner`,
    the kind's defaults, seed 0) succeeds, by the planning model, from ``max_initial_success``
    [0.75] or more of the task's own held-out starts (``[held_out]``: 50 starts, seed 0, neither
    the bench's development nor its test seed): no room left to learn.

:func:`draw_layout` returns the task with the rejection counts and the measured checks;
:func:`generate_layout` the task alone; :func:`task_toml` the file ``robot.tasks.load_task`` reads.

    python -m robot.point2d.layouts --seeds 0-4 --out layouts/   # gen0.toml .. gen4.toml, the counts
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from models.errors import ActiveBGMMError, InvalidInputError
from robot.point2d.task import Point2DTask

__all__ = ["REASONS", "LayoutRules", "GeneratedLayout", "draw_layout", "generate_layout", "layout_name",
           "task_toml", "write_layout", "parse_seeds"]

#: Why a draw is rejected, in the order the checks run.
REASONS = ("goal not free", "start not free", "invalid task", "not teachable", "initial demonstration fails",
           "already solved")

#: The name prefix of a generated layout: seed 3 is ``gen3``.
PREFIX = "gen"


@dataclass(frozen=True)
class LayoutRules:
    """The rules of a draw and of its checks, in units of the region (the module docstring).

    Fractions of a side ``E_i``: ``center_border``, ``half_size``, ``goal_border``, ``start_border``.
    Multiples of the length unit ``ℓ``: ``goal_tolerance``, ``margin``, ``teacher_speed`` and
    ``max_speed`` (per second), ``approach_radius``, ``min_goal_distance``.
    """

    n_obstacles: tuple[int, ...] = (2, 3, 4)
    center_border: float = 0.2
    half_size: tuple[float, float] = (0.025, 0.175)
    goal_border: float = 0.1
    start_border: float = 0.05
    n_starts: int = 2
    goal_tolerance: float = 0.05
    margin: float = 0.12
    teacher_speed: float = 0.5
    approach_radius: float = 0.2
    max_speed: float = 1.0
    min_goal_distance: float = 0.3
    dt: float = 0.05
    teach_draws: int = 20
    min_teachable: float = 0.9
    max_initial_success: float = 0.75
    max_draws: int = 200

    def __post_init__(self):
        if not self.n_obstacles or min(self.n_obstacles) < 0:
            raise InvalidInputError(f"n_obstacles must be non-empty counts >= 0, got {self.n_obstacles!r}")
        lo, hi = self.half_size
        if not (0 < lo <= hi and 2 * self.center_border < 1 and 2 * self.goal_border < 1 and 2 * self.start_border < 1):
            raise InvalidInputError("half_size must be 0 < low <= high and every border < 0.5 of the side")
        if self.n_starts < 1 or self.teach_draws < 1 or self.max_draws < 1:
            raise InvalidInputError("n_starts, teach_draws and max_draws must be >= 1")
        if not (0 <= self.min_teachable <= 1 and 0 < self.max_initial_success <= 1):
            raise InvalidInputError("min_teachable must be in [0, 1] and max_initial_success in (0, 1]")


@dataclass(frozen=True)
class GeneratedLayout:
    """A drawn layout that passed the checks.

    Attributes:
        task: the layout, named ``gen<seed>``.
        seed: its seed; draw: the index ``k`` of the accepted draw.
        rejections: draws rejected before it, by reason (every :data:`REASONS` key).
        teachable: the fraction of region-prior draws the teacher demonstrated.
        initial_success: the initial policy's held-out success by the planning model.
    """

    task: Point2DTask
    seed: int
    draw: int
    rejections: dict[str, int] = field(default_factory=dict)
    teachable: float = 1.0
    initial_success: float = 0.0


class _Rejected(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def layout_name(seed: int) -> str:
    """The name of seed ``seed``'s layout (``gen<seed>``)."""
    return f"{PREFIX}{int(seed)}"


def _table(rng: np.random.Generator, seed: int, rules: LayoutRules, low: np.ndarray, high: np.ndarray) -> dict:
    """One draw, as a task file's table."""
    E = high - low
    ell = 0.5 * float(np.max(E))

    def r(x):  # rounded to 0.001 ℓ
        return (np.round(np.asarray(x) / ell, 3) * ell).tolist()

    n = int(rng.choice(rules.n_obstacles))
    b, (h0, h1) = rules.center_border, rules.half_size
    obstacles = [{"center": r(rng.uniform(low + b * E, high - b * E)), "half_size": r(rng.uniform(h0 * E, h1 * E))}
                 for _ in range(n)]
    goal = r(rng.uniform(low + rules.goal_border * E, high - rules.goal_border * E))
    starts = r(rng.uniform(low + rules.start_border * E, high - rules.start_border * E, size=(rules.n_starts, 2)))
    return {
        "name": layout_name(seed), "kind": "point2d", "dt": rules.dt,
        "region": {"low": low.tolist(), "high": high.tolist()},
        "goal": {"position": goal, "tolerance": r(rules.goal_tolerance * ell)},
        "obstacles": obstacles,
        "demonstrations": {"starts": starts},
        "teacher": {"margin": r(rules.margin * ell), "speed": r(rules.teacher_speed * ell),
                    "approach_radius": r(rules.approach_radius * ell)},
        "rollout": {"max_speed": r(rules.max_speed * ell)},
        "held_out": {"min_goal_distance": r(rules.min_goal_distance * ell)},
    }


def _check_geometry(data: dict) -> None:
    from robot.tasks.geometry import box_signed_distance

    obs = data["obstacles"]
    centers = np.array([o["center"] for o in obs]).reshape(-1, 2)
    halves = np.array([o["half_size"] for o in obs]).reshape(-1, 2)
    margin = data["teacher"]["margin"]

    def clearance(x):
        return box_signed_distance(np.atleast_2d(x), centers, halves).min(axis=1) if len(obs) else np.full(len(x), np.inf)

    goal, starts = np.array(data["goal"]["position"]), np.array(data["demonstrations"]["starts"])
    if clearance(goal[None])[0] < margin:
        raise _Rejected("goal not free")
    near = np.linalg.norm(starts - goal, axis=1) <= data["held_out"]["min_goal_distance"]
    if np.any(clearance(starts) < margin) or np.any(near):
        raise _Rejected("start not free")


def _check_learning(task: Point2DTask, rules: LayoutRules, rng: np.random.Generator) -> tuple[float, float]:
    """``(teachable, initial_success)``, or :class:`_Rejected`."""
    from planner.loop import ActiveLearner
    from robot.point2d.held_out import held_out_starts
    from robot.point2d.world import Point2DWorld

    world = Point2DWorld(task)
    ok = 0
    for x in world.task.sample_free(rules.teach_draws, rng):
        try:
            world.demonstrate(x)
            ok += 1
        except ActiveBGMMError:
            pass
    teachable = ok / rules.teach_draws
    if teachable < rules.min_teachable:
        raise _Rejected("not teachable")
    try:
        learner = ActiveLearner(world, strategy="random", seed=0)
    except ActiveBGMMError:
        raise _Rejected("initial demonstration fails") from None
    starts = held_out_starts(world.task)
    success = float(np.mean(world.planning_model().simulate(learner.poe, starts).success))
    if success >= rules.max_initial_success:
        raise _Rejected("already solved")
    return teachable, success


def draw_layout(seed: int, *, region: tuple = ((-1.0, -1.0), (1.0, 1.0)),
                rules: LayoutRules = LayoutRules()) -> GeneratedLayout:
    """Seed ``seed``'s layout: the first of its draws ``k = 0, 1, ...`` that passes every check.

    Args:
        seed: an integer >= 0; the same seed, region and rules give the same layout.
        region: ``(low, high)`` corners of the region.
        rules: the draw's and the checks' rules.

    Returns:
        The layout, with the rejection counts by reason and the measured checks.

    Raises:
        InvalidInputError: a bad seed or region.
        InfeasibleError: no draw of ``rules.max_draws`` passes (the counts in the message).
    """
    from models.errors import InfeasibleError
    from robot.errors import TaskError
    from robot.tasks.loader import task_from_dict

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError(f"seed must be an integer >= 0, got {seed!r}")
    low, high = (np.asarray(c, dtype=float).reshape(2) for c in region)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise InvalidInputError(f"region must be finite corners with low < high, got {region!r}")
    counts = dict.fromkeys(REASONS, 0)
    for k in range(rules.max_draws):
        data = _table(np.random.default_rng([int(seed), k]), int(seed), rules, low, high)
        try:
            _check_geometry(data)
            try:
                task = task_from_dict(data, f"{layout_name(seed)} (draw {k})")
            except TaskError:
                raise _Rejected("invalid task") from None
            teachable, success = _check_learning(task, rules, np.random.default_rng([int(seed), k, 1]))
        except _Rejected as why:
            counts[why.reason] += 1
            continue
        return GeneratedLayout(task=task, seed=int(seed), draw=k, rejections=counts, teachable=teachable,
                               initial_success=success)
    raise InfeasibleError(f"no layout of seed {seed} passed the checks in {rules.max_draws} draws: {counts}")


def generate_layout(seed: int, *, region: tuple = ((-1.0, -1.0), (1.0, 1.0)),
                    rules: LayoutRules = LayoutRules()) -> Point2DTask:
    """The task of :func:`draw_layout` (``gen<seed>``)."""
    return draw_layout(seed, region=region, rules=rules).task


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise InvalidInputError(f"no TOML value for {v!r}")


def task_toml(task: Point2DTask, comment: str = "") -> str:
    """The task file of ``task`` (its :meth:`~Point2DTask.to_dict`), which :func:`robot.tasks.load_task` reads
    back as the same task; ``comment`` lines head it."""
    data = task.to_dict()
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in data.items() if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
    lines += [f"{k} = {_toml_value(v)}" for k, v in data.items() if k not in tables and k not in arrays
              and v != []]
    for key, rows in arrays.items():
        for row in rows:
            lines += ["", f"[[{key}]]"] + [f"{k} = {_toml_value(v)}" for k, v in row.items()]
    for key, table in tables.items():
        if table:
            lines += ["", f"[{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def write_layout(layout: GeneratedLayout, folder: Path) -> Path:
    """Write ``folder/gen<seed>.toml`` (the rules' outcome in its heading comment); returns the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{layout.task.name}.toml"
    rejected = ", ".join(f"{k}: {v}" for k, v in layout.rejections.items() if v) or "none"
    path.write_text(task_toml(layout.task, (
        f"A random 2D layout drawn by robot.point2d.layouts from seed {layout.seed} (draw {layout.draw}).\n"
        f"Rejected draws before it: {rejected}.\n"
        f"Teacher succeeded from {layout.teachable:.0%} of region-prior draws; the initial policy's held-out "
        f"success (planning model): {layout.initial_success:.2f}.")), encoding="utf-8")
    return path


def parse_seeds(spec: str) -> list[int]:
    """``"0-4"`` -> ``[0, 1, 2, 3, 4]``; ``"1,5,7-8"`` -> ``[1, 5, 7, 8]``.

    Raises:
        InvalidInputError: a part is not ``N`` or ``A-B`` with ``0 <= A <= B``.
    """
    out: list[int] = []
    for part in filter(None, (p.strip() for p in str(spec).split(","))):
        a, sep, b = part.partition("-")
        try:
            lo, hi = int(a), int(b if sep else a)
        except ValueError:
            raise InvalidInputError(f"seeds: {part!r} is not N or A-B") from None
        if lo < 0 or hi < lo:
            raise InvalidInputError(f"seeds: {part!r} must have 0 <= A <= B")
        out += range(lo, hi + 1)
    if not out:
        raise InvalidInputError(f"seeds: no seed in {spec!r}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m robot.point2d.layouts", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0-4", help="seeds: N, A-B, or a comma-separated list of them")
    p.add_argument("--out", type=Path, required=True, help="folder of the gen<seed>.toml files")
    args = p.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except InvalidInputError as exc:
        p.error(str(exc))
    print("| layout | draws | " + " | ".join(REASONS) + " | teachable | initial success |")
    print("|---" * (len(REASONS) + 5) + "|")
    for seed in seeds:
        layout = draw_layout(seed)
        path = write_layout(layout, args.out)
        print(f"| {layout.task.name} | {layout.draw + 1} | " + " | ".join(str(layout.rejections[r]) for r in REASONS)
              + f" | {layout.teachable:.2f} | {layout.initial_success:.2f} |", flush=True)
        print(f"  {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

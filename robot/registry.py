"""The task kinds: for each ``kind``, where its pieces live (one entry per kind).

A new task kind is one new package (``robot/<kind>/``: its task and task-file parser,
scene, teacher, rollout, world, the module assembling its query problem) and one entry
in :data:`KINDS`.
The pieces are named ``"module:attribute"`` and imported on first use, so that
a kind's heavy dependencies (pinocchio, FCL, MuJoCo) load only when it is used.

The world class carries the rest of the kind (see :class:`planner.world.World`):
its ``defaults`` (BGMM and planner settings) and ``query_problem(policy, **options)``
(the kind's :class:`~planner.problems.Problem`, assembled from planner's terms
and constraints).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from models.errors import InvalidInputError

__all__ = [
    "DEFAULTS",
    "KINDS",
    "TaskKind",
    "build_problem",
    "defaults",
    "make_world",
    "planner_defaults",
    "query_figure",
    "resolve",
    "task_defaults",
    "task_figures",
    "task_kind",
]


@dataclass(frozen=True)
class TaskKind:
    """Where one task kind's pieces live, each as ``"module:attribute"``.

    Attributes:
        task: the parser of the kind's task file, ``parse_task(data, source) -> task``
            (checks what the data alone can tell; in ``robot/<kind>/task_file.py``).
        world: the simulated world class, ``World(task, seed=...)``, with the
            kind's ``defaults`` and ``query_problem`` (:class:`planner.world.World`).
        validate: ``validate(task) -> None``, the load-time checks that need the
            kind's geometry, teacher or collision world; raises
            :class:`~robot.errors.TaskError` naming the source and the key
            (``None``: nothing beyond the data to check).
        figures: ``figures(learners, out) -> list[Path]``, the kind's own figures
            of a run (``learners``: ``(strategy, seed) -> ActiveLearner``).
        query_figure: ``query_figure(learner, queries, path) -> Path``, the picture a
            teacher is shown with the next queries (a session's ``next``).
    """

    task: str
    world: str
    validate: str | None = None
    figures: str | None = None
    query_figure: str | None = None


#: ``kind`` -> its pieces.
KINDS: dict[str, TaskKind] = {
    "point2d": TaskKind(task="robot.point2d.task_file:parse_task", world="robot.point2d.world:Point2DWorld",
                        validate="robot.point2d.teacher:validate_task",
                        figures="robot.point2d.figures:run_figures", query_figure="robot.point2d.figures:query_figure"),
    "panda": TaskKind(task="robot.panda.task_file:parse_task", world="robot.panda.world:PandaWorld",
                      validate="robot.panda.feasibility:validate_task", figures="robot.panda.world:render_queries",
                      query_figure="robot.panda.world:query_figure"),
}


def resolve(ref: str) -> Any:
    """The attribute named by ``"module:attribute"`` (imports the module)."""
    module_name, _, name = ref.partition(":")
    return getattr(importlib.import_module(module_name), name)


def task_kind(kind: str) -> TaskKind:
    """The registry entry of ``kind``.

    Raises:
        InvalidInputError: ``kind`` is not in :data:`KINDS`.
    """
    if kind not in KINDS:
        raise InvalidInputError(f"unknown task kind {kind!r} (known kinds: {', '.join(sorted(KINDS))})")
    return KINDS[kind]


def make_world(task: Any, seed: int = 0) -> Any:
    """The simulated world of ``task`` (its kind's world class, seeded with ``seed``)."""
    return resolve(task_kind(task.kind).world)(task, seed=seed)


def defaults(kind: str) -> dict:
    """The BGMM and planner defaults of a task kind (its world class's ``defaults``)."""
    return resolve(task_kind(kind).world).defaults


def task_defaults(task: Any) -> dict:
    """The loop's settings of ``task``'s world (its class's ``defaults_for(task)``), without building it."""
    return dict(resolve(task_kind(task.kind).world).defaults_for(task))


def planner_defaults(kind: str) -> dict:
    """The :class:`~planner.query.QueryPlanner` keyword arguments of a task kind's :func:`defaults`."""
    from planner.problems import planner_kwargs

    return planner_kwargs(defaults(kind))


def build_problem(task: Any, policy: Any, world: Any = None, **options) -> Any:
    """The query :class:`~planner.problems.Problem` of ``task`` for ``policy``.

    Args:
        world: the simulated world whose checks the problem uses (built with
            :func:`make_world` when ``None``).
        options: passed to the world's ``query_problem`` (e.g. ``beta``).
    """
    world = world if world is not None else make_world(task)
    return world.query_problem(policy, **options)


def task_figures(kind: str, learners: dict, out: Path) -> list[Path]:
    """The figures of a run that belong to its task kind (none when the kind has no ``figures``)."""
    entry = task_kind(kind)
    return [] if entry.figures is None else list(resolve(entry.figures)(learners, out))


def query_figure(kind: str, learner: Any, queries: Any, path: Path) -> Path | None:
    """The teacher's picture of the next ``queries`` (``None`` when the kind has no ``query_figure``)."""
    entry = task_kind(kind)
    return None if entry.query_figure is None else resolve(entry.query_figure)(learner, queries, path)


class _Defaults(Mapping):
    """``kind -> defaults(kind)``, read on access (a kind's modules load only when asked for)."""

    def __getitem__(self, kind: str) -> dict:
        if kind not in KINDS:
            raise KeyError(kind)
        return defaults(kind)

    def __iter__(self) -> Iterator[str]:
        return iter(KINDS)

    def __len__(self) -> int:
        return len(KINDS)


#: ``kind -> defaults``, the per-kind BGMM and planner settings (read from each kind's world class).
DEFAULTS: Mapping[str, dict] = _Defaults()

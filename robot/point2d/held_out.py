"""The fixed held-out starts of the 2D task: free, away from the goal, and with a path the teacher can follow."""

from __future__ import annotations

import functools

import numpy as np

from models.errors import InfeasibleError
from robot.point2d.teacher import VisibilityPlanner
from robot.point2d.task import Point2DTask

__all__ = ["held_out_starts"]


def held_out_starts(task: Point2DTask, n: int | None = None, seed: int | None = None) -> np.ndarray:
    """A fixed, deterministic set of evaluation starts.

    Points are drawn uniformly in the region (generator seeded with
    ``seed``) and kept, in draw order, when their clearance is at least
    ``teacher.margin``, their distance to the goal exceeds
    ``held_out.min_goal_distance`` and the teacher's planner finds a path
    from them to the goal.

    Args:
        task: the task.
        n: number of starts (default ``task.held_out.n``).
        seed: seed (default ``task.held_out.seed``).

    Returns:
        ``(n, 2)`` read-only array; the same for the same ``(task, n, seed)``.
    """
    n = task.held_out.n if n is None else int(n)
    seed = task.held_out.seed if seed is None else int(seed)
    return _held_out_starts(task, n, seed)


@functools.lru_cache(maxsize=32)
def _held_out_starts(task: Point2DTask, n: int, seed: int) -> np.ndarray:
    planner = VisibilityPlanner(task, task.teacher.margin)
    rng = np.random.default_rng(seed)
    kept: list[np.ndarray] = []
    drawn = 0
    while len(kept) < n:
        x = rng.uniform(task.low, task.high, size=(max(64, n), 2))
        drawn += len(x)
        mask = task.is_free(x, task.teacher.margin) & (
            task.distance_to_goal(x) > task.held_out.min_goal_distance
        )
        for p in x[mask]:
            if len(kept) < n and planner.has_path(p):
                kept.append(p)
        if not kept and drawn >= 100_000:
            raise InfeasibleError(
                f"task {task.name!r}: no feasible held-out start found in {drawn} draws"
            )
    out = np.array(kept)
    out.setflags(write=False)
    return out

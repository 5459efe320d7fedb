r"""The planner's own model of the 2D task: the point's dynamics and the rectangles, no simulator.

A query strategy may predict what the current policy does from a start, but
not ask MuJoCo or the teacher. This model integrates the same point as
:mod:`robot.point2d.scene` in closed form, for a whole batch of starts at
once: the velocity actuator :math:`f = k_v (u - \dot q)` on a mass :math:`m`,
stepped by MuJoCo's implicit-in-velocity integrator with the scene's substep
:math:`h`, is

.. math::
    v_{k+1} = \frac{v_k + \alpha u}{1 + \alpha}, \qquad
    q_{k+1} = q_k + h\, v_{k+1}, \qquad \alpha = h k_v / m,

and a contact is a substep position (or the period's end) whose exact
clearance to an obstacle is below the point's radius. The stopping rules are
those of :func:`robot.point2d.rollout.rollout` (goal reached at the start of a
period; collision; left the region at the end of a period; non-finite command;
timeout), so the verdicts agree with a MuJoCo rollout (``tests/test_planning_model.py``
pins the agreement rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.errors import InvalidInputError
from robot.point2d.scene import KV, MAX_TIMESTEP, POINT_MASS, POINT_RADIUS
from robot.tasks.point2d import Point2DTask

__all__ = ["VERDICTS", "Outcomes", "PointPlanningModel"]

#: Verdict codes of :attr:`Outcomes.verdicts`, in the order of their codes (0 = success).
VERDICTS = ("success", "collision", "left region", "timeout", "invalid action")


@dataclass(frozen=True)
class Outcomes:
    """Predicted rollouts from a batch of starts.

    Attributes:
        starts: ``(N, D)`` starts.
        verdicts: ``(N,)`` codes into :data:`VERDICTS`.
        steps: ``(N,)`` control periods executed.
        paths: per start, the ``(T_i + 1, D)`` visited states (``None`` unless recorded).
    """

    starts: np.ndarray
    verdicts: np.ndarray
    steps: np.ndarray
    paths: tuple[np.ndarray, ...] | None = None

    @property
    def success(self) -> np.ndarray:
        """``(N,)`` mask of the predicted successes."""
        return self.verdicts == 0

    def reasons(self) -> list[str]:
        """The verdict of each start by name (``""`` for a success, as in :class:`Rollout`)."""
        return ["" if v == 0 else VERDICTS[v] for v in self.verdicts]


class PointPlanningModel:
    """Batched closed-form rollouts of a policy on a :class:`Point2DTask`.

    Args:
        task: the task (its region, goal, rectangles, ``dt`` and rollout limits).
    """

    def __init__(self, task: Point2DTask):
        if not isinstance(task, Point2DTask):
            raise InvalidInputError(f"PointPlanningModel needs a Point2DTask, got {type(task).__name__}")
        self.task = task
        self.n_substeps = max(1, math.ceil(task.dt / MAX_TIMESTEP - 1e-9))
        self.substep = task.dt / self.n_substeps
        self.alpha = self.substep * KV / POINT_MASS

    @property
    def low(self) -> np.ndarray:
        return self.task.low

    @property
    def high(self) -> np.ndarray:
        return self.task.high

    def sample_starts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` starts uniform on the query region's feasible set (the region prior ``p_sim``)."""
        return self.task.sample_free(int(n), rng, self.task.query_margin)

    def _contact(self, x: np.ndarray) -> np.ndarray:
        """Whether each point's sphere penetrates a rectangle (the task's exact clearance)."""
        if not self.task.obstacles:
            return np.zeros(len(x), dtype=bool)
        return self.task.clearance(x) < POINT_RADIUS

    def simulate(self, policy, starts, *, record: bool = False, max_time: float | None = None) -> Outcomes:
        """Roll ``policy.predict`` out from every row of ``starts`` at once.

        Args:
            policy: maps ``(N, 2)`` states to ``(N, 2)`` mean commands.
            starts: ``(N, 2)`` starts.
            record: keep every start's visited states (``Outcomes.paths``).
            max_time: time limit (default ``task.rollout.max_time``).

        Raises:
            InvalidInputError: ``starts`` is not a finite ``(N, 2)`` array, or
                the policy returns the wrong shape.
        """
        task = self.task
        X = np.array(starts, dtype=float)
        if X.ndim != 2 or X.shape[1] != 2 or not np.all(np.isfinite(X)):
            raise InvalidInputError(f"starts must be a finite (N, 2) array, got shape {X.shape}")
        max_time = task.rollout.max_time if max_time is None else float(max_time)
        if not (math.isfinite(max_time) and max_time > 0):
            raise InvalidInputError(f"max_time must be finite and > 0, got {max_time!r}")
        n, h, a = len(X), self.substep, self.alpha
        V = np.zeros_like(X)
        verdicts = np.full(n, VERDICTS.index("timeout"))
        steps = np.zeros(n, dtype=int)
        active = np.ones(n, dtype=bool)
        paths = [[x.copy()] for x in X] if record else None
        goal, tol, lim = task.goal_position, task.goal_tolerance, task.rollout.max_speed
        lo, hi = task.low, task.high
        for _ in range(math.ceil(max_time / task.dt - 1e-9)):
            idx = np.flatnonzero(active)
            reached = np.linalg.norm(X[idx] - goal, axis=1) <= tol
            verdicts[idx[reached]] = 0
            active[idx[reached]] = False
            idx = idx[~reached]
            if len(idx) == 0:
                break
            U = np.asarray(policy.predict(X[idx]), dtype=float)
            if U.shape != (len(idx), 2):
                raise InvalidInputError(f"policy.predict must return ({len(idx)}, 2), got {U.shape}")
            bad = ~np.all(np.isfinite(U), axis=1)
            verdicts[idx[bad]] = VERDICTS.index("invalid action")
            active[idx[bad]] = False
            idx, U = idx[~bad], np.clip(U[~bad], -lim, lim)
            x, v = X[idx], V[idx]
            contact = np.zeros(len(idx), dtype=bool)
            for _ in range(self.n_substeps):
                contact |= self._contact(x)  # MuJoCo detects contacts at the pre-step state
                v = (v + a * U) / (1.0 + a)
                x = x + h * v
            contact |= self._contact(x)
            X[idx], V[idx] = x, v
            steps[idx] += 1
            if record:
                for j, i in enumerate(idx):
                    paths[i].append(x[j].copy())
            verdicts[idx[contact]] = VERDICTS.index("collision")
            active[idx[contact]] = False
            rest = idx[~contact]
            out = ~np.all((X[rest] >= lo) & (X[rest] <= hi), axis=1)
            verdicts[rest[out]] = VERDICTS.index("left region")
            active[rest[out]] = False
        idx = np.flatnonzero(active)
        verdicts[idx[np.linalg.norm(X[idx] - goal, axis=1) <= tol]] = 0
        return Outcomes(
            starts=np.array(starts, dtype=float),
            verdicts=verdicts,
            steps=steps,
            paths=tuple(np.array(p) for p in paths) if record else None,
        )

"""The query problem of each task kind: which terms, which constraints, which exact check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from models.errors import InvalidInputError

from .constraints.base import Constraint
from .constraints.rectangles import BoxClearance
from .terms.base import Term
from .terms.information_density import InformationDensity
from .terms.region_prior import RegionPrior

__all__ = ["Problem", "point2d_problem", "build_problem", "DEFAULTS", "planner_defaults"]

#: Per task kind: BGMM components, q components, draws per q component, q-fit
#: iteration cap (None: the fit's own default), extra uniform IPOPT starts, and
#: options of the multi-start IPOPT (:class:`~planner.multistart.MultiStartSolver`).
#: The Panda's runs stop at 100 iterations (converged runs take 25-100; the few
#: that wander to 200 cost a whole core for 1.7 s) and at tolerance 1e-6.
#: Measured trade-offs in README.md.
DEFAULTS = {
    "point2d": {"n_components": 8, "q_components": 6, "n_draws": 8, "qfit_max_iter": None, "extra_starts": 6,
                "solver_options": {}},
    "panda": {"n_components": 20, "q_components": 10, "n_draws": 8, "qfit_max_iter": 30, "extra_starts": 0,
              "solver_options": {"tol": 1e-6, "max_iter": 100}},
}


def planner_defaults(kind: str) -> dict:
    """The :class:`~planner.query.QueryPlanner` keyword arguments of :data:`DEFAULTS` for a task kind."""
    if kind not in DEFAULTS:
        raise InvalidInputError(f"no defaults for task kind {kind!r}")
    d = DEFAULTS[kind]
    opts = {"n_components": d["q_components"], "n_draws": d["n_draws"], "extra_starts": d["extra_starts"],
            "solver_options": dict(d["solver_options"])}
    if d["qfit_max_iter"] is not None:
        opts["qfit_options"] = {"max_iter": d["qfit_max_iter"]}
    return opts


@dataclass(frozen=True)
class Problem:
    """The pieces a :class:`~planner.query.QueryPlanner` is built from.

    Attributes:
        terms, constraints: of the NLP.
        low, high: the query region.
        feasibility: exact check ``x -> margin`` independent of the NLP (``>= 0`` is feasible).
    """

    terms: Sequence[Term]
    constraints: Sequence[Constraint]
    low: np.ndarray
    high: np.ndarray
    feasibility: Callable[[np.ndarray], float] | None = None


def point2d_problem(task, policy, beta: float = 1.0) -> Problem:
    """``H2(p_ep(u|x)) + β log p_sim(x)`` on the task's region, outside every obstacle.

    The NLP keeps ``task.query_margin`` of clearance from every rectangle
    (smooth signed distance); the exact check is the task's own exact signed
    distance and region test.
    """
    terms = [InformationDensity(policy, part="epistemic"), RegionPrior(task.low, task.high, beta=beta)]
    constraints = []
    if task.obstacles:
        constraints.append(
            BoxClearance(
                [o.center for o in task.obstacles], [o.half_size for o in task.obstacles], margin=task.query_margin
            )
        )

    def feasibility(x: np.ndarray) -> float:
        x = np.asarray(x, dtype=float)
        inside = float(min(np.min(x - task.low), np.min(task.high - x)))
        clear = float(task.clearance(x)) - task.query_margin if task.obstacles else np.inf
        return min(inside, clear)

    return Problem(terms, constraints, np.asarray(task.low), np.asarray(task.high), feasibility)


def build_problem(task, policy, world=None, **options) -> Problem:
    """Dispatch on ``task.kind`` (``world``: the simulated world, used by the Panda's exact checks)."""
    kind = getattr(task, "kind", None)
    if kind == "point2d":
        return point2d_problem(task, policy, **options)
    if kind == "panda":
        from .panda_problem import panda_problem

        return panda_problem(task, policy, world=world, **options)
    raise InvalidInputError(f"no query problem for task kind {kind!r}")

"""The pieces a query planner is built from (:class:`Problem`), and a task kind's defaults as planner options.

Each task kind assembles its own :class:`Problem` from the terms and
constraints of :mod:`planner.terms` and :mod:`planner.constraints` (for the
built-in kinds: ``robot/<kind>/problem.py``); the planner knows no kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from .constraints.base import Constraint
from .terms.base import Term

__all__ = ["Problem", "planner_kwargs"]


def planner_kwargs(defaults: Mapping) -> dict:
    """The :class:`~planner.query.QueryPlanner` keyword arguments of a task kind's defaults.

    Args:
        defaults: ``{"q_components", "n_draws", "qfit_max_iter" (None: the fit's own
            default), "extra_starts", "solver_options", ...}`` (other keys, such as
            the BGMM's ``n_components``, are not the planner's and are ignored).
    """
    d = defaults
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

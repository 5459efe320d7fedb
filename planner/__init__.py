"""Query planning: target terms, GMM approximation, multi-start IPOPT, active-learning loop.

The names below load their modules on first use (PEP 562), so that importing a light submodule
(``planner.defaults``) does not import CasADi.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lazy import lazy_exports

__all__ = [
    "LocalSolution",
    "MultiStartSolver",
    "QFitResult",
    "ReverseKLFit",
    "Query",
    "QueryPlanner",
    "QueryResult",
    "plan_queries",
    "Target",
]

#: Where each exported name lives.
_HOMES = {
    "LocalSolution": ".multistart",
    "MultiStartSolver": ".multistart",
    "QFitResult": ".qfit",
    "ReverseKLFit": ".qfit",
    "Query": ".query",
    "QueryPlanner": ".query",
    "QueryResult": ".query",
    "plan_queries": ".query",
    "Target": ".target",
}

if TYPE_CHECKING:
    from .multistart import LocalSolution, MultiStartSolver
    from .qfit import QFitResult, ReverseKLFit
    from .query import Query, QueryPlanner, QueryResult, plan_queries
    from .target import Target


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

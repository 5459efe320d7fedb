"""Query planning: target terms, GMM approximation, multi-start IPOPT, active-learning loop."""

from .multistart import LocalSolution, MultiStartSolver
from .qfit import QFitResult, ReverseKLFit
from .query import Query, QueryPlanner, QueryResult, plan_queries
from .target import Target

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

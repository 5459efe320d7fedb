"""Query strategies: where the next demonstrations should start.

Each is a :class:`QueryStrategy` selected by name (``--strategy NAME`` on the
command line, :func:`make_strategy` from code):

- ``paper``: the paper's rule (the reproduction row);
- ``random``: uniformly random feasible starts (the baseline);
- ``coverage``: where the policy is predicted to fail most densely (rollout-aware);
- ``rollout_uncertainty``: failing starts ranked by the epistemic entropy along their predicted path;
- ``frontier``: the predicted failure nearest to a predicted success;
- ``staged``: ``frontier`` until the monitor stalls, then ``rollout_uncertainty``;
- ``visits``: the predicted failure that most predicted failing paths pass near;
- ``planned``: the planner's optima of a smooth form of ``visits``' score (IPOPT solutions under the task's constraints).
"""

from __future__ import annotations

import inspect

from models.errors import InvalidInputError

from .base import PlanningModel, QueryContext, QueryStrategy, StrategyResult
from .coverage import CoverageStrategy
from .frontier import FrontierStrategy
from .paper import PaperStrategy
from .planned import PlannedStrategy
from .random_start import RandomStrategy
from .rollout_uncertainty import RolloutUncertaintyStrategy
from .staged import StagedStrategy
from .visits import VisitsStrategy

__all__ = [
    "PlanningModel",
    "QueryContext",
    "QueryStrategy",
    "StrategyResult",
    "PaperStrategy",
    "RandomStrategy",
    "CoverageStrategy",
    "FrontierStrategy",
    "RolloutUncertaintyStrategy",
    "StagedStrategy",
    "VisitsStrategy",
    "PlannedStrategy",
    "STRATEGIES",
    "ALIASES",
    "DEFAULT_STRATEGY",
    "resolve_strategy",
    "resolve_strategies",
    "make_strategy",
]

#: Name -> class of every strategy.
STRATEGIES: dict[str, type[QueryStrategy]] = {
    cls.name: cls for cls in (PaperStrategy, RandomStrategy, CoverageStrategy, RolloutUncertaintyStrategy,
                     FrontierStrategy, StagedStrategy, VisitsStrategy, PlannedStrategy)
}

#: Older names of strategies (``active`` was the paper's rule).
ALIASES = {"active": "paper"}

#: The strategy of ``run_queries.py`` and :class:`planner.loop.ActiveLearner` when none is named
#: (the learning-curve benchmark's best on the built-in tasks: docs/benchmarks.md).
DEFAULT_STRATEGY = "visits"


def resolve_strategy(name: str) -> str:
    """The name in :data:`STRATEGIES` that ``name`` stands for (itself, or the strategy of an :data:`ALIASES` entry).

    Raises:
        InvalidInputError: ``name`` is neither a strategy nor an alias.
    """
    resolved = ALIASES.get(name, name) if isinstance(name, str) else name
    if resolved not in STRATEGIES:
        raise InvalidInputError(f"unknown strategy {name!r}; known strategies: {', '.join(sorted(STRATEGIES))}")
    return resolved


def resolve_strategies(spec: str, default: str) -> tuple[str, ...]:
    """The strategies of ``spec``, names or aliases separated by commas (:func:`resolve_strategy`), each once,
    in order; ``both`` stands for ``default`` and ``random`` (``random`` and ``paper`` where ``default`` is
    ``random``).

    Raises:
        InvalidInputError: an unknown name, or none at all.
    """
    out: list[str] = []
    for name in (n.strip() for n in spec.split(",")):
        if name == "both":
            names = (default, "random") if default != "random" else ("random", "paper")
        elif name:
            try:
                names = (resolve_strategy(name),)
            except InvalidInputError as exc:
                raise InvalidInputError(f"{exc}, or both") from None
        else:
            names = ()
        out.extend(n for n in names if n not in out)
    if not out:
        raise InvalidInputError("needs at least one strategy name")
    return tuple(out)


def make_strategy(name: str | QueryStrategy, **options) -> QueryStrategy:
    """The strategy called ``name`` (or an alias of it, :func:`resolve_strategy`) with ``options`` (a strategy
    object is returned as is).

    Raises:
        InvalidInputError: an unknown name, an unknown option, or an option of the wrong type or range.
    """
    if isinstance(name, QueryStrategy):
        if options:
            raise InvalidInputError("options cannot be given with a strategy object")
        return name
    name = resolve_strategy(name)
    cls = STRATEGIES[name]
    allowed = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise InvalidInputError(
            f"strategy {name!r} has no option {unknown[0]!r}; its options: {', '.join(allowed) or 'none'}")
    return cls(**options)

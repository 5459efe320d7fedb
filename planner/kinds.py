"""What a task kind sets for the loop: its default strategy, the strategies' options, its tracker, the ``auto`` stabilizer."""

from __future__ import annotations

import inspect

import numpy as np

from models.poe import CalibratedTracker, ProductOfExperts

from .strategies import DEFAULT_STRATEGY, STRATEGIES

__all__ = ["DEFAULT_WITHOUT_MODEL", "LOOSE_SLOPE_FACTOR", "STABILIZERS", "stabilizer_candidates", "auto_stabilizer", "default_strategy",
           "kind_strategy_options", "kind_tracker"]

#: Older names of strategies (``active`` was the paper's rule).
#: How the stabilising tracker's covariance is set: fitted to the demonstrations' residuals every refit
#: with the kind's anchor (``calibrated``, :class:`models.poe.CalibratedTracker`), the same fit held at the
#: floor at the goal (``goal-anchored``: the tracker holds the goal, docs/math.md §8), that fit with a
#: looser slope (``goal-anchored-loose``), or the LQR's own (``fixed``); ``auto`` chooses among them every
#: refit (:func:`auto_stabilizer`, the candidates of :func:`stabilizer_candidates`).
STABILIZERS = ("auto", "calibrated", "goal-anchored", "goal-anchored-loose", "fixed")
#: ``goal-anchored-loose``: the goal-anchored fit with its slope times this (twice the standard deviation
#: away from the goal, as tight at it): the BGMM keeps more of the demonstrated motion where the
#: tracker is not needed to reach the goal.
LOOSE_SLOPE_FACTOR = 4.0


#: The default of a world without a planning model (measured on the Panda, README: the
#: paper's rule fell from 0.36 / 0.38 to 0.04 / 0.06 held-out success over 5 rounds, random
#: stayed at 0.44 / 0.28).
DEFAULT_WITHOUT_MODEL = "random"


def default_strategy(world) -> str:
    """The world's own measured default (``world.defaults["strategy"]``) if it names one; else
    :data:`planner.strategies.DEFAULT_STRATEGY` where the world (or its class) has a planning model,
    else :data:`DEFAULT_WITHOUT_MODEL`."""
    own = world.defaults.get("strategy")
    if own is not None:
        return own
    has_model = world.planning_model is not None
    return DEFAULT_STRATEGY if has_model or not STRATEGIES[DEFAULT_STRATEGY].needs_model else DEFAULT_WITHOUT_MODEL


def kind_strategy_options(world, strategy, options: dict | None = None) -> dict:
    """``options`` with the world kind's candidate count (``world.defaults["n_candidates"]``) added where the
    strategy, given by name, takes ``n_candidates`` and the options do not set it."""
    options = dict(options or {})
    count = world.defaults.get("n_candidates")
    if (count is not None and isinstance(strategy, str) and "n_candidates" not in options
            and strategy in STRATEGIES and "n_candidates" in inspect.signature(STRATEGIES[strategy]).parameters):
        options["n_candidates"] = count  # the kind's count unless given
    return options


_KIND = object()


def kind_tracker(base, defaults, anchor=_KIND, slope_factor: float = 1.0) -> CalibratedTracker:
    """The (unfitted) :class:`~models.poe.CalibratedTracker` of a task kind around ``base``: its ``defaults``'
    ``tracker_anchor`` (``None`` when absent; ``anchor`` given overrides it) and ``tracker_axes``
    (``"isotropic"`` when absent), with ``slope_factor``."""
    anchor = defaults.get("tracker_anchor") if anchor is _KIND else anchor
    return CalibratedTracker(base, anchor=anchor, axes=defaults.get("tracker_axes", "isotropic"),
                             slope_factor=slope_factor)


def stabilizer_candidates(base, defaults, states, actions) -> dict:
    """The trackers of :data:`STABILIZERS` fitted to ``(states, actions)``, in ``auto``'s order of preference:
    ``calibrated`` (the kind's fit), ``goal-anchored`` (absent where the kind's fit already is),
    ``goal-anchored-loose`` and ``fixed`` (``base``, the LQR's own)."""
    out = {"calibrated": kind_tracker(base, defaults).fit(states, actions)}
    if out["calibrated"].anchor != "floor":
        out["goal-anchored"] = kind_tracker(base, defaults, anchor="floor").fit(states, actions)
    out["goal-anchored-loose"] = kind_tracker(base, defaults, anchor="floor",
                                              slope_factor=LOOSE_SLOPE_FACTOR).fit(states, actions)
    out["fixed"] = base
    return out


def auto_stabilizer(model, policy, trackers: dict, starts, fidelity=None) -> tuple[str, dict[str, float], dict]:
    """``--stabilizer auto``'s choice among ``trackers`` (name → tracker, in order of preference):
    ``(name, rates, errors)`` with ``rates`` each one's success predicted by the planning ``model`` from
    ``starts`` and ``errors`` the reproduction errors it measured (of the kept candidates).

    The candidates whose predicted success is within one start's worth (``1 / len(starts)``) of the
    best are kept; of those, the one whose product of experts reproduces the demonstrations best
    (``fidelity(poe)``, :meth:`planner.loop.ActiveLearner.reproduction_error`), so that goal reaching
    is never bought with fidelity; ties (or no ``fidelity``) keep the first in order.
    """
    poes = {name: ProductOfExperts(policy, tracker) for name, tracker in trackers.items()}
    rates = {name: float(np.mean(model.simulate(poe, starts).success)) for name, poe in poes.items()}
    best = max(rates.values())
    kept = [name for name in poes if rates[name] >= best - 1.0 / max(len(starts), 1) - 1e-12]
    if fidelity is None or len(kept) == 1:
        return kept[0], rates, {}
    errors = {name: fidelity(poes[name]) for name in kept}
    return min(kept, key=lambda name: (errors[name], kept.index(name))), rates, errors

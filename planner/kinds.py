"""What a task kind sets for the loop: its default strategy, the strategies' options, its tracker, the ``auto`` stabilizer."""

from __future__ import annotations

import inspect

import numpy as np

from models.errors import InvalidInputError
from models.local_tracker import LocalTracker
from models.poe import CalibratedTracker, ProductOfExperts

from .strategies import DEFAULT_STRATEGY, STRATEGIES

__all__ = ["DEFAULT_WITHOUT_MODEL", "FIDELITY_GUARD", "LOCAL_INFLATION", "LOOSE_SLOPE_FACTOR", "SLOPE_FACTORS", "AUTO_SLOPES", "STABILIZERS", "fitted_stabilizer", "executed_tracker", "stabilizer_candidates", "auto_stabilizer", "default_strategy",
           "kind_strategy_options", "kind_tracker"]

#: How the stabilising tracker's covariance is set: fitted to the demonstrations' residuals every refit
#: with the kind's anchor (``calibrated``, :class:`models.poe.CalibratedTracker`), the same fit held at the
#: floor at the goal (``goal-anchored``: the tracker holds the goal, docs/math.md §8), that fit with a
#: looser slope (``goal-anchored-mid``, ``goal-anchored-loose``: :data:`SLOPE_FACTORS`), the goal-anchored
#: fit loosened near the BGMM's data (``goal-anchored-local``: :class:`models.local_tracker.LocalTracker`),
#: or the LQR's own (``fixed``); ``auto`` chooses among them every refit (:func:`auto_stabilizer`, the
#: candidates of :func:`stabilizer_candidates`).
STABILIZERS = ("auto", "calibrated", "goal-anchored", "goal-anchored-mid", "goal-anchored-loose", "goal-anchored-local",
               "fixed")
#: The goal-anchored fits' slope factors ``c`` (``Σ_s = (c a d² + b) I``): as tight at the goal, ``√c`` times
#: the standard deviation away from it, so that the BGMM keeps more of the demonstrated motion where the
#: tracker is not needed to reach the goal. Which one reproduces a motion best depends on the motion
#: (docs/math.md §8).
SLOPE_FACTORS = {"goal-anchored": 1.0, "goal-anchored-mid": 2.0, "goal-anchored-loose": 4.0}
#: The goal-anchored fits among ``auto``'s candidates.
AUTO_SLOPES = ("goal-anchored", "goal-anchored-loose")
#: ``goal-anchored-loose``'s factor.
LOOSE_SLOPE_FACTOR = SLOPE_FACTORS["goal-anchored-loose"]
#: ``goal-anchored-local``'s inflation ``c``: at a demonstrated state the tracker's variance is ``1 + c = 16``
#: times the goal-anchored one (4 times its standard deviation), the loose tracker's factor squared; with
#: ``c = 3`` and ``c = 63`` the LASA shapes were reproduced no better.
LOCAL_INFLATION = 15.0
#: ``auto`` keeps no tracker whose reproduction error is above this many times the smallest, whatever its
#: predicted success (on the LASA shapes a tracker the monitor preferred by more than two standard errors
#: reproduced the demonstrations three times worse and missed held-out goals; 1.5 and 2 chose alike there).
FIDELITY_GUARD = 2.0


#: The default of a world without a planning model (on the Panda the paper's rule fell behind
#: random: the Panda's learning curves in docs/benchmarks.md).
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


def stabilizer_candidates(base, defaults, states, actions, policy) -> dict:
    """The trackers ``auto`` chooses among, fitted to ``(states, actions)`` (and, for the local one, to the
    fitted BGMM ``policy``), in its order of preference: ``calibrated`` (the kind's fit), ``goal-anchored``
    (absent where the kind's fit already is), ``goal-anchored-loose``, ``goal-anchored-local`` and ``fixed``
    (``base``, the LQR's own). ``goal-anchored-mid`` is a setting only: as a candidate it changed the 2D
    layouts' choices without a measured gain there."""
    names = ("calibrated", *AUTO_SLOPES, "goal-anchored-local", "fixed")
    return {name: fitted_stabilizer(name, base, defaults, states, actions, policy) for name in names
            if not (name == "goal-anchored" and _calibrated_is_goal_anchored(base, defaults))}


def _calibrated_is_goal_anchored(base, defaults) -> bool:
    """Whether the kind's calibrated fit is floor-anchored already (``goal-anchored`` is then ``calibrated``)."""
    return kind_tracker(base, defaults).anchor == "floor"


def fitted_stabilizer(name: str, base, defaults, states, actions, policy=None):
    """The tracker of the setting ``name`` (not ``auto``) fitted to ``(states, actions)``; the local one
    also to the fitted BGMM ``policy``."""
    if name == "fixed":
        return base
    if name == "calibrated":
        return kind_tracker(base, defaults).fit(states, actions)
    if name == "goal-anchored-local":
        if policy is None:
            raise InvalidInputError("the goal-anchored-local tracker needs the fitted BGMM policy")
        inner = fitted_stabilizer("goal-anchored", base, defaults, states, actions)
        return LocalTracker.of_policy(inner, policy, LOCAL_INFLATION)
    return kind_tracker(base, defaults, anchor="floor", slope_factor=SLOPE_FACTORS[name]).fit(states, actions)


def auto_stabilizer(policy, trackers: dict, success, fidelity=None, n_starts: int = 1,
                    goal_ball=None) -> tuple[str, dict, dict]:
    """``--stabilizer auto``'s choice among ``trackers`` (name → tracker, in order of preference):
    ``(name, rates, reproductions)`` with ``rates`` each candidate's predicted success (``success(poe)``,
    the monitor's, from ``n_starts`` region-prior starts) and ``reproductions`` the
    :class:`~planner.fidelity.Reproduction` (``fidelity(poe)``, from the demonstrations' starts) of the
    candidates kept. Every candidate's product carries ``goal_ball``.

    With ``fidelity``, a candidate whose reproduction error is above :data:`FIDELITY_GUARD` times the
    smallest is not kept. Of the rest, those whose predicted success is not resolved below the best's are
    kept: within two binomial standard errors of it, and never less than one start's worth
    (``1 / n_starts``); of those, the one that reaches the goal from the most demonstrations' starts and
    then reproduces the demonstrations best (smallest mean error), so that goal reaching is never bought
    with fidelity (docs/math.md §8); ties (or no ``fidelity``) keep the earlier candidate.
    """
    poes = {name: ProductOfExperts(policy, tracker, goal_ball=goal_ball) for name, tracker in trackers.items()}
    rates = {name: float(success(poe)) for name, poe in poes.items()}
    measured = {} if fidelity is None else {name: fidelity(poe) for name, poe in poes.items()}
    least = min((r.error for r in measured.values()), default=0.0)
    faithful = [name for name in poes if not measured or measured[name].error <= FIDELITY_GUARD * least + 1e-12]
    best = max(rates[name] for name in faithful)
    n = max(int(n_starts), 1)
    margin = max(1.0 / n, 2.0 * float(np.sqrt(best * (1.0 - best) / n)))
    kept = [name for name in faithful if rates[name] >= best - margin - 1e-12]
    reproductions = {name: measured[name] for name in kept if name in measured}
    if not reproductions:
        return kept[0], rates, {}
    return min(kept, key=lambda name: (-reproductions[name].reached_fraction, reproductions[name].error,
                                       kept.index(name))), rates, reproductions


def executed_tracker(setting: str, base, defaults, states, actions, auto=None,
                     policy=None) -> tuple[str, object, dict, dict]:
    """The executed policy's tracker under the stabilizer ``setting``, fitted to ``(states, actions)`` (and to
    the fitted BGMM ``policy``, which the local tracker needs): ``(name, tracker, rates, reproductions)``.

    With ``auto = (policy, success, fidelity, n_starts, goal_ball)`` (``setting == "auto"`` and a planning model),
    :func:`auto_stabilizer`'s choice among :func:`stabilizer_candidates` (its ``rates`` and
    ``reproductions``); else the setting's own tracker (``auto`` without a model is ``calibrated``;
    ``goal-anchored`` is ``calibrated`` where the kind's fit is floor-anchored already), with empty dicts.
    """
    if auto is not None:
        policy, success, fidelity, n_starts, goal_ball = auto
        trackers = stabilizer_candidates(base, defaults, states, actions, policy)
        name, rates, reproductions = auto_stabilizer(policy, trackers, success, fidelity, n_starts, goal_ball)
        return name, trackers[name], rates, reproductions
    name = "calibrated" if setting == "auto" else setting
    if name == "goal-anchored" and _calibrated_is_goal_anchored(base, defaults):
        name = "calibrated"
    return name, fitted_stabilizer(name, base, defaults, states, actions, policy), {}, {}

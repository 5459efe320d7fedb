"""What a task kind sets for the loop: its default strategy, the strategies' options, its tracker, the ``auto`` stabilizer."""

from __future__ import annotations

import inspect

import numpy as np

from models.poe import CalibratedTracker, ProductOfExperts

from .strategies import DEFAULT_STRATEGY, STRATEGIES

__all__ = ["DEFAULT_WITHOUT_MODEL", "STABILIZERS", "STRATEGY_ALIASES", "auto_stabilizer", "default_strategy",
           "kind_strategy_options", "kind_tracker"]

#: Older names of strategies (``active`` was the paper's rule).
STRATEGY_ALIASES = {"active": "paper"}
#: How the stabilising tracker's covariance is set: the LQR's own (``fixed``) or
#: fitted to the demonstrations' residuals every refit (``calibrated``, :class:`models.poe.CalibratedTracker`).
STABILIZERS = ("auto", "calibrated", "fixed")


#: The default of a world without a planning model (measured on the Panda, README: the
#: paper's rule fell from 0.36 / 0.38 to 0.04 / 0.06 held-out success over 5 rounds, random
#: stayed at 0.44 / 0.28).
DEFAULT_WITHOUT_MODEL = "random"


def default_strategy(world) -> str:
    """The world's own measured default (``world.defaults["strategy"]``) if it names one; else
    :data:`planner.strategies.DEFAULT_STRATEGY` where the world (or its class) has a planning model,
    else :data:`DEFAULT_WITHOUT_MODEL`."""
    own = (getattr(world, "defaults", None) or {}).get("strategy")
    if own is not None:
        return own
    has_model = callable(getattr(world, "planning_model", None))
    return DEFAULT_STRATEGY if has_model or not STRATEGIES[DEFAULT_STRATEGY].needs_model else DEFAULT_WITHOUT_MODEL


def kind_strategy_options(world, strategy, options: dict | None = None) -> dict:
    """``options`` with the world kind's candidate count (``world.defaults["n_candidates"]``) added where the
    strategy, given by name, takes ``n_candidates`` and the options do not set it."""
    options = dict(options or {})
    count = (getattr(world, "defaults", None) or {}).get("n_candidates")
    if (count is not None and isinstance(strategy, str) and "n_candidates" not in options
            and strategy in STRATEGIES and "n_candidates" in inspect.signature(STRATEGIES[strategy]).parameters):
        options["n_candidates"] = count  # the kind's count unless given
    return options


def kind_tracker(base, defaults) -> CalibratedTracker:
    """The (unfitted) :class:`~models.poe.CalibratedTracker` of a task kind around ``base``: its ``defaults``'
    ``tracker_anchor`` (``None`` when absent) and ``tracker_axes`` (``"isotropic"`` when absent)."""
    return CalibratedTracker(base, anchor=defaults.get("tracker_anchor"), axes=defaults.get("tracker_axes", "isotropic"))


def auto_stabilizer(model, policy, calibrated, fixed, starts) -> tuple[str, dict[str, float]]:
    """``--stabilizer auto``'s choice: ``("calibrated" | "fixed", rates)``, the tracker whose product of
    experts with ``policy`` the planning ``model`` predicts to succeed from more of ``starts``
    (``rates``: each one's predicted success; a tie keeps the calibrated one)."""
    rates = {name: float(np.mean(model.simulate(ProductOfExperts(policy, tracker), starts).success))
             for name, tracker in (("calibrated", calibrated), ("fixed", fixed))}
    return ("fixed" if rates["fixed"] > rates["calibrated"] else "calibrated"), rates

"""A refit of the BGMM from several initialisations, the one the monitor predicts best kept (docs/math.md §10)."""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from models.bgmm import BGMMPolicy
from models.poe import ProductOfExperts

__all__ = ["Refit", "fit_random_states", "refit"]


class Refit(NamedTuple):
    """The kept fit: its predicted success (``None``: not measured, a single fit without ``auto``), the
    stabilizer's name and tracker, and the tracker choice's :class:`~planner.fidelity.Reproduction`
    (``None`` when not measured)."""

    monitor: float | None
    stabilizer: str
    tracker: object
    reproduction: object


def fit_random_states(seed: int, n: int) -> list[int]:
    """The BGMM seeds of a refit with ``n`` initialisations: ``seed`` itself first (``n = 1`` is the single
    fit), then ``n - 1`` 32-bit seeds drawn from ``numpy.random.SeedSequence([seed, 13])``."""
    extra = np.random.SeedSequence([int(seed), 13]).generate_state(int(n) - 1) if n > 1 else []
    return [int(seed)] + [int(x) for x in extra]


def refit(policy: BGMMPolicy, random_states: list[int], states, actions, choose_tracker: Callable,
          monitor: Callable, previous=None, goal_ball=None) -> Refit:
    """Fit ``policy`` on ``(states, actions)``; with several ``random_states``, fit a copy from each and keep,
    in ``policy`` itself (the object a query problem holds), the fit whose executed policy has the highest
    ``monitor(poe)``, the earliest on ties.

    ``choose_tracker(policy) -> (name, tracker, rates, reproductions)`` is the executed tracker's choice
    (:func:`~planner.kinds.executed_tracker`); its ``rates[name]``, when present, is that fit's monitor.
    ``previous`` (the last refit's kept fit, a fitted policy or its
    :class:`~models.posterior.VariationalPosterior`): one more candidate, fitted from it
    (:meth:`BGMMPolicy.fit` ``init``, a warm start) after the fresh ones, kept only when the monitor
    predicts it strictly better (docs/math.md §10). ``goal_ball``: the executed products' (their monitor,
    where ``choose_tracker`` gives none).
    """
    if len(random_states) == 1 and previous is None:
        policy.random_state = random_states[0]
        policy.fit(states, actions)
        name, tracker, rates, reproductions = choose_tracker(policy)
        return Refit(rates.get(name), name, tracker, reproductions.get(name))
    best, kept = None, None
    inits = [(random_state, None) for random_state in random_states] + ([(random_states[0], previous)]
                                                                        if previous is not None else [])
    for random_state, init in inits:
        candidate = BGMMPolicy(**(policy.get_params() | {"random_state": random_state})).fit(states, actions, init)
        name, tracker, rates, reproductions = choose_tracker(candidate)
        rate = rates.get(name)
        rate = float(monitor(ProductOfExperts(candidate, tracker, goal_ball=goal_ball))) if rate is None else rate
        if best is None or rate > best.monitor + 1e-12:
            best, kept = Refit(rate, name, tracker, reproductions.get(name)), candidate
    policy.__dict__.update(vars(kept))  # the fitted state, random_state included
    return best

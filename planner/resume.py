"""The part of a learner's state a later process needs to continue its rounds (a session's next command)."""

from __future__ import annotations

import numpy as np

from models.errors import InvalidInputError
from models.posterior import VariationalPosterior, data_digest

__all__ = ["Resumable"]


class Resumable:
    """:meth:`state` and :meth:`restore` of an :class:`~planner.loop.ActiveLearner` (a mixin: it reads the
    learner's ``rng``, ``results``, ``warm_q``, ``rounds_before``, ``monitor_trace`` and ``policy``), and the
    chain of warm-started fits (``fit_warm``) that :meth:`state` carries to the next process."""

    def _init_fit_warm(self, fit_warm, warm_fit: dict | None) -> None:
        """Check ``fit_warm`` and the ``warm_fit`` state entry a learner continues (before its first fit)."""
        if not isinstance(fit_warm, (bool, np.bool_)):
            raise InvalidInputError(f"fit_warm must be true or false, got {fit_warm!r}")
        self.fit_warm = bool(fit_warm) and self.model is not None
        self._warm_chain = None  # (kept fit's posterior, its data's digest, the warm start it was fitted from)
        self._warm_given = warm_fit is not None
        if warm_fit is not None:
            if not self.fit_warm:
                raise InvalidInputError("warm_fit continues a chain of warm-started fits: it needs fit_warm "
                                        "(and a planning model)")
            if not isinstance(warm_fit, dict) or not {"kept", "data", "warm_start"} <= set(warm_fit):
                raise InvalidInputError("warm_fit must be the 'fit_warm' entry of a learner's state "
                                        "(keys kept, data, warm_start)")
            start = warm_fit["warm_start"]
            self._warm_chain = (VariationalPosterior.from_dict(warm_fit["kept"]), str(warm_fit["data"]),
                                None if start is None else VariationalPosterior.from_dict(start))

    def warm_start(self, states: np.ndarray, actions: np.ndarray) -> VariationalPosterior | None:
        """The warm start of a refit on ``(states, actions)`` (``None`` without ``fit_warm`` or a fit before).

        The last kept fit, except on the very data that fit was made on (a learner continued from a
        :meth:`state`, refitting what that learner had fitted): then the warm start that fit came from,
        so the continued learner's fit is the one it continues, bit for bit (docs/math.md §10).
        """
        if not self.fit_warm or self._warm_chain is None:
            return None
        kept, digest, start = self._warm_chain
        return start if digest == data_digest(states, actions) else kept

    def _keep_fit(self, warm: VariationalPosterior | None, states: np.ndarray, actions: np.ndarray) -> None:
        """Record the refit just kept (``fit_warm``): the next refit's warm start."""
        if self.fit_warm:
            self._warm_chain = (VariationalPosterior.of(self.policy), data_digest(states, actions), warm)

    def state(self) -> dict:
        """What a later process needs to continue this learner's sequence of rounds (JSON-serialisable).

        ``rng``: the strategy's random state; ``q``: the last round's ``q`` (the warm
        start); ``rounds``: rounds planned so far; with ``fit_warm``, ``fit_warm``: the kept fit's
        variational posterior, its data's digest and the warm start it came from (the ``warm_fit`` of
        the learner that continues). :meth:`restore` is its inverse.
        """
        q = self.results[-1].q if self.results else self.warm_q
        out = {
            "rng": self.rng.bit_generator.state,
            "rounds": self.rounds_before + len(self.results),
            "monitor_trace": list(self.monitor_trace),
            "q": None if q is None else {"weights": q.weights.tolist(), "means": q.means.tolist(),
                                         "covariances": q.covariances.tolist()},
        }
        if self.fit_warm and self._warm_chain is not None:
            kept, digest, start = self._warm_chain
            out["fit_warm"] = {"kept": kept.to_dict(), "data": digest,
                               "warm_start": None if start is None else start.to_dict()}
        return out

    def restore(self, state: dict) -> "Resumable":
        """Continue from :meth:`state` (before any round of this object); returns self.

        Raises:
            InvalidInputError: this learner has planned a round already, or the state holds a chain of
                warm-started fits that this learner was not built to continue (``warm_fit``).
        """
        from models.mixtures import GaussianMixture

        if self.results:
            raise InvalidInputError("restore: this learner has already planned a round")
        if "fit_warm" in state and self.fit_warm and not self._warm_given:
            raise InvalidInputError("restore: the state continues a chain of warm-started fits; build the learner "
                                    "with warm_fit=state['fit_warm'] so that its fit is that chain's")
        self.rng.bit_generator.state = state["rng"]
        self.rounds_before = int(state["rounds"])
        self.monitor_trace = [float(v) for v in state.get("monitor_trace", [])]
        q = state.get("q")
        self.warm_q = None if q is None else GaussianMixture(q["weights"], q["means"], q["covariances"])
        return self

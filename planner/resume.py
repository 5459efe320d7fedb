"""The part of a learner's state a later process needs to continue its rounds (a session's next command)."""

from __future__ import annotations

from models.errors import InvalidInputError

__all__ = ["Resumable"]


class Resumable:
    """:meth:`state` and :meth:`restore` of an :class:`~planner.loop.ActiveLearner` (a mixin: it reads the
    learner's ``rng``, ``results``, ``warm_q``, ``rounds_before`` and ``monitor_trace``)."""

    def state(self) -> dict:
        """What a later process needs to continue this learner's sequence of rounds (JSON-serialisable).

        ``rng``: the strategy's random state; ``q``: the last round's ``q`` (the warm
        start); ``rounds``: rounds planned so far. :meth:`restore` is its inverse.
        """
        if getattr(self, "fit_warm", False):
            raise InvalidInputError("a learner with fit_warm is not resumable: each of its fits depends on the "
                                    "fits before it, which a resumed learner cannot repeat")
        q = self.results[-1].q if self.results else self.warm_q
        return {
            "rng": self.rng.bit_generator.state,
            "rounds": self.rounds_before + len(self.results),
            "monitor_trace": list(self.monitor_trace),
            "q": None if q is None else {"weights": q.weights.tolist(), "means": q.means.tolist(),
                                         "covariances": q.covariances.tolist()},
        }

    def restore(self, state: dict) -> "Resumable":
        """Continue from :meth:`state` (before any round of this object); returns self."""
        from models.mixtures import GaussianMixture

        if self.results:
            raise InvalidInputError("restore: this learner has already planned a round")
        self.rng.bit_generator.state = state["rng"]
        self.rounds_before = int(state["rounds"])
        self.monitor_trace = [float(v) for v in state.get("monitor_trace", [])]
        q = state.get("q")
        self.warm_q = None if q is None else GaussianMixture(q["weights"], q["means"], q["covariances"])
        return self

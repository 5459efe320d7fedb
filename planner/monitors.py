"""The loop's two monitors and its stopping rule (docs/math.md §10): predicted success and fidelity."""

from __future__ import annotations

import numpy as np

from .fidelity import Reproduction, reproduce

__all__ = ["Monitors"]


class Monitors:
    """The monitors of an :class:`~planner.loop.ActiveLearner` (a mixin: it reads the learner's ``model``,
    ``monitor`` starts, ``poe``, ``world``, ``demonstrations``, ``stop_at`` and ``max_reproduction_error``).

    Both monitors are computed once per fit (``_monitor_rate`` and ``_reproduction``, reset by the refit, as
    is ``_references``, the demonstrations the fidelity monitor compares with).
    """

    def predicted_success(self) -> float | None:
        """The monitor: predicted success from the fixed region-prior starts (``None`` without a model)."""
        if self.model is None:
            return None
        if self._monitor_rate is None:
            self._monitor_rate = self._monitor_success(self.poe)
        return self._monitor_rate

    def reproduction_error(self) -> float | None:
        """The fidelity monitor: the mean :func:`~planner.fidelity.path_distance` of the planning model's
        rollouts of :attr:`poe` from every demonstration's start to that demonstration, in the policy's
        state units (``None`` without a model). Needs no teacher and no simulator."""
        if self.model is None:
            return None
        if self._reproduction is None:
            self._reproduction = self._reproduction_of(self.poe)
        return self._reproduction.error

    def _reproduction_of(self, policy) -> Reproduction:
        """The :class:`~planner.fidelity.Reproduction` of ``policy`` (the executed one, or a candidate of
        ``auto``) from the demonstrations' starts."""
        if self._references is None:  # the demonstrations' starts and policy-space states, once per fit
            self._references = (np.array([d.start for d in self.demonstrations]),
                                [self.world.to_policy_space(d).states for d in self.demonstrations])
        starts, refs = self._references
        return reproduce(self.model, policy, starts, refs)

    def would_stop(self, monitor: float | None) -> bool:
        """The stopping rule: the monitor reaches :attr:`stop_at` and the fidelity monitor is within
        :attr:`max_reproduction_error` (never without a planning model)."""
        if monitor is None or monitor < self.stop_at:
            return False
        error = self.reproduction_error()
        return error is None or error <= self.max_reproduction_error

    def observe_monitor(self) -> float | None:
        """This round's monitor (:meth:`predicted_success`), appended to :attr:`monitor_trace`: call it once
        per round, before :meth:`propose` (:meth:`round` and a session's ``next`` do)."""
        monitor = self.predicted_success()
        if monitor is not None:
            self.monitor_trace.append(monitor)
        return monitor

    def _monitor_success(self, policy) -> float:
        """The fraction of the monitor's starts from which the planning model predicts ``policy`` succeeds."""
        return float(np.mean(self.model.simulate(policy, self.monitor).success))

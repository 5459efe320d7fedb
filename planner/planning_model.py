"""What a task's planning model offers the loop and the strategies (:class:`PlanningModel`)."""

from __future__ import annotations

import numpy as np

__all__ = ["PlanningModel"]


class PlanningModel:
    """The task's own model of what a policy does from a start (no simulator, no teacher).

    ``simulate(policy, starts)`` returns an object with a boolean ``success``
    array ``(N,)`` and, with ``record=True``, ``paths`` (one ``(T_i + 1, D)``
    array of visited states per start); see ``robot.point2d.planning_model``.
    A strategy needs only :meth:`simulate` (any object with it will do); the loop also
    calls the two optional capabilities below, whose defaults leave the model as it is.
    """

    def simulate(self, policy, starts: np.ndarray, *, record: bool = False):
        """The outcomes of ``policy`` rolled out from ``starts`` ``(N, D)``."""
        raise NotImplementedError

    def calibrated(self, demonstrations) -> PlanningModel:
        """The model with what it identifies from the demonstrations the learner holds (the loop calls
        it at every refit; e.g. the Panda's servo gain, ``robot.panda.planning_model``). Default: itself."""
        return self

    def parallel(self, n_jobs: int) -> PlanningModel:
        """The same model with its rollouts split over ``n_jobs`` processes and the same outcomes (the
        loop asks for its ``n_jobs`` when above 1). Default: itself, in one process."""
        return self

r"""A tracker that gives way to the BGMM near the demonstrations (docs/math.md §8, "goal-anchored-local").

The covariance of a fitted :class:`~models.poe.CalibratedTracker` is inflated where the BGMM has data:

.. math::
    \Sigma_l(x) = \big(1 + c\, w(x)\big)\, \Sigma_s(x), \qquad
    w(x) = \exp\!\big(-\tfrac12 \min_k \delta_k^2(x)\big), \quad
    \delta_k^2(x) = (x - m_k^x)^\top (S_k^{xx})^{-1} (x - m_k^x),

with :math:`m_k^x, S_k^{xx}` the state block of the BGMM predictive's components (the same
:math:`\delta_k^2` as the conditioning's, docs/math.md §2). At a demonstrated state :math:`w \approx 1`
and the tracker is :math:`1 + c` times looser in variance, so the product follows the demonstrated
motion; a few component scales away :math:`w \to 0` and the tracker is the calibrated one, which takes
over where the BGMM has no data. At the goal the demonstrations end, so there :math:`w` is large too and
the goal is held by the goal ball (:mod:`models.goal_ball`).
"""

from __future__ import annotations

import numpy as np

from ._validation import as_finite_array, frozen
from .errors import InvalidInputError
from .poe import CalibratedTracker

__all__ = ["LocalTracker"]


class LocalTracker:
    """:math:`\\Sigma_l(x) = (1 + c\\, w(x))\\, \\Sigma_s(x)` round a fitted calibrated tracker (module docstring).

    Args:
        tracker: the fitted :class:`~models.poe.CalibratedTracker` (its mean and :math:`\\Sigma_s`).
        locations: ``(K, Dx)`` the components' state locations :math:`m_k^x`.
        scales: ``(K, Dx, Dx)`` their state scale matrices :math:`S_k^{xx}`.
        inflation: :math:`c \\ge 0`.
    """

    def __init__(self, tracker: CalibratedTracker, locations, scales, inflation: float):
        if not isinstance(tracker, CalibratedTracker):
            raise InvalidInputError(f"tracker must be a CalibratedTracker, got {type(tracker).__name__}")
        loc = as_finite_array(locations, "locations", ndim=2)
        S = as_finite_array(scales, "scales", ndim=3)
        if loc.shape[1] != tracker.dim or S.shape != (len(loc), tracker.dim, tracker.dim):
            raise InvalidInputError(f"locations {loc.shape} and scales {S.shape} do not fit a {tracker.dim}-D tracker")
        if isinstance(inflation, bool) or not (np.isfinite(inflation) and inflation >= 0):
            raise InvalidInputError(f"inflation must be finite and >= 0, got {inflation!r}")
        self.tracker = tracker
        self.locations = frozen(loc)
        self.scales = frozen(S)
        self._precisions = np.linalg.inv(S)
        self.inflation = float(inflation)
        self.goal = tracker.goal
        self.dt = tracker.dt

    @classmethod
    def of_policy(cls, tracker: CalibratedTracker, policy, inflation: float) -> "LocalTracker":
        """The local tracker round ``tracker`` near the data of a fitted BGMM ``policy`` (its state block)."""
        pred, dx = policy.predictive_, policy.n_states_
        return cls(tracker, pred.locations[:, :dx], pred.scales[:, :dx, :dx], inflation)

    @property
    def dim(self) -> int:
        return self.tracker.dim

    def mean(self, X) -> np.ndarray:
        return self.tracker.mean(X)

    def predict(self, X) -> np.ndarray:
        return self.tracker.mean(X)

    def nearness(self, X) -> np.ndarray:
        """:math:`w(x)`: ``(N,)`` for ``(N, Dx)``, a float for ``(Dx,)``."""
        X = as_finite_array(X, "x")
        d = np.atleast_2d(X)[:, None, :] - self.locations[None]
        w = np.exp(-0.5 * np.einsum("nki,kij,nkj->nk", d, self._precisions, d).min(axis=1))
        return w if X.ndim == 2 else float(w[0])

    def covariance_at(self, X) -> np.ndarray:
        """``Σ_l(x)``: ``(N, D, D)`` for ``(N, D)`` states, ``(D, D)`` for one."""
        X = as_finite_array(X, "x")
        factor = 1.0 + self.inflation * np.asarray(self.nearness(X))
        return factor[..., None, None] * self.tracker.covariance_at(X)

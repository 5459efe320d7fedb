"""A stabilising linear tracker and its product of experts with the BGMM policy (math.md §8)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from ._validation import as_finite_array, frozen
from .conditioning import PARTS
from .errors import InvalidInputError, NotFittedError
from .mixtures import GaussianMixture

__all__ = ["LinearTracker", "CalibratedTracker", "ProductOfExperts", "TRACKER_AXES"]

#: How :class:`CalibratedTracker` shapes its covariance: one variance, or one per action axis.
TRACKER_AXES = ("isotropic", "per-axis")


class LinearTracker:
    """Discrete-time LQR tracker toward a goal for ``x_{t+1} = x_t + dt · u``.

    With ``A = I``, ``B = dt · I``, state cost ``Q = q·I`` and control cost
    ``R = r·I``, ``P`` solves the discrete algebraic Riccati equation and::

        K   = (R + BᵀPB)⁻¹ BᵀPA
        p_s(u | x) = N(u | K (x_goal - x), Σ_s),   Σ_s = (R + BᵀPB)⁻¹

    Args:
        goal: ``(D,)`` goal state.
        dt: control period.
        state_weight, control_weight: ``q`` and ``r`` (or full matrices).
    """

    def __init__(self, goal, dt: float, state_weight=1.0, control_weight=1.0):
        self.goal = frozen(as_finite_array(goal, "goal", ndim=1))
        if not np.isfinite(dt) or dt <= 0:
            raise InvalidInputError(f"dt must be positive, got {dt}")
        d = self.goal.shape[0]
        Q = np.asarray(state_weight, dtype=float) * (np.eye(d) if np.ndim(state_weight) == 0 else 1.0)
        R = np.asarray(control_weight, dtype=float) * (np.eye(d) if np.ndim(control_weight) == 0 else 1.0)
        if Q.shape != (d, d) or R.shape != (d, d):
            raise InvalidInputError(f"state_weight and control_weight must be scalars or ({d}, {d}) matrices")
        A, B = np.eye(d), dt * np.eye(d)
        P = solve_discrete_are(A, B, Q, R)
        M = R + B.T @ P @ B
        self.dt = float(dt)
        self.gain = frozen(np.linalg.solve(M, B.T @ P @ A))
        cov = np.linalg.inv(M)
        self.covariance = frozen(0.5 * (cov + cov.T))

    @property
    def dim(self) -> int:
        return self.goal.shape[0]

    def mean(self, X) -> np.ndarray:
        """``μ_s(x) = K (x_goal - x)`` for ``(N, D)`` or ``(D,)``."""
        X = as_finite_array(X, "x")
        if X.shape[-1] != self.dim:
            raise InvalidInputError(f"x must have {self.dim} columns, got shape {X.shape}")
        return (self.goal - X) @ self.gain.T

    def predict(self, X) -> np.ndarray:
        return self.mean(X)

    def covariance_at(self, X) -> np.ndarray:
        """``Σ_s`` for each state: ``(N, D, D)`` for ``(N, D)`` states, ``(D, D)`` for one."""
        X = as_finite_array(X, "x")
        return np.broadcast_to(self.covariance, X.shape[:-1] + self.covariance.shape)


class CalibratedTracker:
    r"""The LQR tracker with a covariance fitted to the demonstrations' residuals.

    The tracker's mean :math:`\mu_s(x) = K (x_g - x)` is exact at the goal and
    wrong by an amount that grows with the distance to it (the teacher slows
    down near the goal and goes around obstacles far from it). Its covariance
    is therefore modelled as isotropic and growing with the squared distance,

    .. math::
        \Sigma_s(x) = (a \lVert x - x_g \rVert^2 + b) I,

    with :math:`(a, b)` the least-squares fit of the per-axis squared residuals
    :math:`r_t = \lVert u_t - \mu_s(x_t) \rVert^2 / D` of the demonstrated pairs on
    :math:`(d_t^2, 1)`, clipped to ``a >= 1e-6`` and ``b >= floor``. In the
    product of experts the tracker then takes over near the goal, where the
    BGMM's own mean may settle short of it, and far from the data, where the
    BGMM's (total, Student-t) covariance is large.

    **Anchored fit** (``anchor = f``): where the residuals are not monotone in the
    distance (a teacher that goes around obstacles at mid range and travels
    straight far away), the joint fit can end at ``a ≈ 0`` with ``b`` the mean
    residual everywhere, and the tracker is then weakest exactly where it is
    exact. The anchored fit measures ``b`` where it applies: the mean residual of
    the fraction ``f`` of the pairs nearest the goal, then ``a`` by least squares of
    :math:`r_t - b` on :math:`d_t^2` through the origin (same clips).

    **Floor-anchored fit** (``anchor = "floor"``): ``b`` is the floor itself and ``a`` the
    least-squares slope of :math:`r_t - b` on :math:`d_t^2` through the origin. The residuals
    near the goal measure how the teacher *arrives* (at speed, then stopping), not where the
    flow ends: the tracker's fixed point is the goal exactly, while the BGMM's conditional mean
    there is biased by the mixture's smoothing. The product's fixed point moves off the goal by
    about that bias times :math:`b / (b + σ_b^2)`, so a ``b`` measured from the residuals leaves
    it off by a multiple of the floor's offset, enough for the rollouts to settle short of the
    goal's tolerance once the data grows (docs/math.md §8).

    **Per-axis fit** (``axes="per-axis"``): the same fit on each action axis's own squared
    residual :math:`(u_{t,j} - \mu_{s,j}(x_t))^2`, so that

    .. math::
        \Sigma_s(x) = \operatorname{diag}_j\big(a_j \lVert x - x_g \rVert^2 + b_j\big).

    For actions in mixed units (the Panda's cup twist: m/s and a yaw rate in rad/s) one
    isotropic variance is the mean of very different residuals: the demonstrated yaw rates
    (up to 2 rad/s) make it too tight for the translations' scale it does not fit and, on
    the yaw rate, tight enough to pull the product's yaw rate toward the tracker's; through
    the BGMM's correlation of yaw rate and speed that slows the translation too. Per axis, the
    yaw rate's own residuals set its variance.

    Args:
        tracker: the :class:`LinearTracker` whose mean is kept.
        floor: smallest ``b`` (variance at the goal).
        anchor: ``None`` (the joint fit), the fraction ``f ∈ (0, 1)`` of the anchored fit, or
            ``"floor"`` (the floor-anchored fit).
        axes: ``"isotropic"`` (one variance for all action axes) or ``"per-axis"``.
        slope_factor: ``c >= 1``, the fitted slope is multiplied by it (``Σ_s = (c a d² + b) I``): a
            tracker ``√c`` times looser in standard deviation away from the goal, as tight at the goal.

    Attributes:
        slope_, offset_: ``a`` and ``b`` (floats; ``(D,)`` arrays with ``axes="per-axis"``).
    """

    def __init__(self, tracker: LinearTracker, floor: float = 1e-4, anchor: float | None = None,
                 axes: str = "isotropic", slope_factor: float = 1.0):
        if not isinstance(tracker, LinearTracker):
            raise InvalidInputError(f"tracker must be a LinearTracker, got {type(tracker).__name__}")
        if not (np.isfinite(floor) and floor > 0):
            raise InvalidInputError(f"floor must be finite and > 0, got {floor!r}")
        named = anchor is None or (isinstance(anchor, str) and anchor == "floor")
        fraction = (isinstance(anchor, (int, float, np.floating)) and not isinstance(anchor, bool)
                    and np.isfinite(anchor) and 0 < anchor < 1)
        if not (named or fraction):
            raise InvalidInputError(f"anchor must be None, 'floor' or a fraction in (0, 1), got {anchor!r}")
        if axes not in TRACKER_AXES:
            raise InvalidInputError(f"axes must be one of {TRACKER_AXES}, got {axes!r}")
        if isinstance(slope_factor, bool) or not (np.isfinite(slope_factor) and slope_factor >= 1.0):
            raise InvalidInputError(f"slope_factor must be finite and >= 1, got {slope_factor!r}")
        self.slope_factor = float(slope_factor)
        self.axes = axes
        self.tracker = tracker
        self.floor = float(floor)
        self.anchor = anchor if named else float(anchor)
        self.goal = tracker.goal
        self.dt = tracker.dt

    @property
    def dim(self) -> int:
        return self.tracker.dim

    def fit(self, states, actions) -> "CalibratedTracker":
        """Fit ``(a, b)`` to demonstrated ``states`` ``(N, D)`` and ``actions`` ``(N, D)``; returns self."""
        S = as_finite_array(states, "states", ndim=2)
        A = as_finite_array(actions, "actions", ndim=2)
        if S.shape != A.shape or S.shape[1] != self.dim:
            raise InvalidInputError(
                f"states and actions must both be (N, {self.dim}), got {S.shape} and {A.shape}")
        if len(S) < 2:
            raise InvalidInputError(f"the calibration needs at least 2 pairs, got {len(S)}")
        d2 = np.sum((S - self.goal) ** 2, axis=1)
        if self.axes == "isotropic":
            slope, self.offset_ = self._fit_axis(np.mean((A - self.tracker.mean(S)) ** 2, axis=1), d2)
            self.slope_ = self.slope_factor * slope
            return self
        fits = [self._fit_axis(r, d2) for r in ((A - self.tracker.mean(S)) ** 2).T]
        self.slope_ = frozen(self.slope_factor * np.array([a for a, _ in fits]))
        self.offset_ = frozen(np.array([b for _, b in fits]))
        return self

    def _fit_axis(self, resid: np.ndarray, d2: np.ndarray) -> tuple[float, float]:
        """``(a, b)`` of the squared residuals ``resid (N,)`` on the squared goal distances ``d2 (N,)``."""
        if self.anchor is None:
            coef, *_ = np.linalg.lstsq(np.stack([d2, np.ones_like(d2)], axis=1), resid, rcond=None)
            return float(max(coef[0], 1e-6)), float(max(coef[1], self.floor))
        if self.anchor == "floor":
            offset = self.floor
        else:
            near = np.argsort(d2, kind="stable")[: max(2, int(np.ceil(self.anchor * len(d2))))]
            offset = float(max(np.mean(resid[near]), self.floor))
        slope = np.sum((resid - offset) * d2) / np.sum(d2 ** 2) if np.any(d2 > 0) else 0.0
        return float(max(slope, 1e-6)), offset

    def mean(self, X) -> np.ndarray:
        return self.tracker.mean(X)

    def predict(self, X) -> np.ndarray:
        return self.tracker.mean(X)

    def covariance_at(self, X) -> np.ndarray:
        """``Σ_s(x) = (a d² + b) I`` (per axis: ``diag_j(a_j d² + b_j)``): ``(N, D, D)`` for ``(N, D)`` states,
        ``(D, D)`` for one."""
        if not hasattr(self, "slope_"):
            raise NotFittedError("CalibratedTracker is not fitted; call fit(states, actions) first")
        X = as_finite_array(X, "x")
        if X.shape[-1] != self.dim:
            raise InvalidInputError(f"x must have {self.dim} columns, got shape {X.shape}")
        d2 = np.sum((X - self.goal) ** 2, axis=-1)
        if self.axes == "isotropic":
            return (self.slope_ * d2 + self.offset_)[..., None, None] * np.eye(self.dim)
        return (d2[..., None] * self.slope_ + self.offset_)[..., None] * np.eye(self.dim)


class ProductOfExperts:
    """``p(u | x) ∝ p_bgmm(u | x) · p_s(u | x)``: a policy that is safe to roll out.

    The BGMM conditional is moment matched (``part``, default total) to a GMM
    and multiplied by the tracker's Gaussian (math.md §8); where the BGMM is
    uncertain its covariances are large and the tracker dominates. With a
    ``goal_ball`` (:class:`~models.goal_ball.GoalBall`) every action, mean or
    sample, is projected so that it approaches the goal inside the ball.
    """

    def __init__(self, policy, tracker: "LinearTracker | CalibratedTracker", part: str = "total", goal_ball=None):
        if part not in PARTS:
            raise InvalidInputError(f"part must be one of {PARTS}, got {part!r}")
        self.policy = policy
        self.tracker = tracker
        self.part = part
        self.goal_ball = goal_ball

    def _final(self, X, U) -> np.ndarray:
        return U if self.goal_ball is None else self.goal_ball.project(X, U)

    def condition(self, x) -> GaussianMixture:
        """The product mixture for one state (unbatched) or a batch ``(N, Dx)``."""
        cond = self.policy.condition(x)
        if cond.means.shape[-1] != self.tracker.dim:
            raise InvalidInputError(
                f"the tracker acts in {self.tracker.dim} dimensions, the policy in {cond.means.shape[-1]}"
            )
        return cond.moment_matched(self.part).product(self.tracker.mean(x), self.tracker.covariance_at(x))

    def predict(self, X) -> np.ndarray:
        """Mean action of the product mixture (projected by the goal ball)."""
        return self._final(X, self.condition(X).mean())

    def sample(self, X, rng=None) -> np.ndarray:
        """One action per state from the product mixture (projected by the goal ball)."""
        rng = np.random.default_rng(rng)
        mix = self.condition(X)
        if not mix.batch_shape:
            return self._final(X, mix.sample(1, rng)[0])
        return self._final(X, np.stack([mix[b].sample(1, rng)[0] for b in range(len(mix))]))

"""A stabilising linear tracker and its product of experts with the BGMM policy (math.md §8)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from ._validation import as_finite_array, frozen
from .conditioning import PARTS
from .errors import InvalidInputError
from .mixtures import GaussianMixture

__all__ = ["LinearTracker", "ProductOfExperts"]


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


class ProductOfExperts:
    """``p(u | x) ∝ p_bgmm(u | x) · p_s(u | x)``: a policy that is safe to roll out.

    The BGMM conditional is moment matched (``part``, default total) to a GMM
    and multiplied by the tracker's Gaussian (math.md §8); where the BGMM is
    uncertain its covariances are large and the tracker dominates.
    """

    def __init__(self, policy, tracker: LinearTracker, part: str = "total"):
        if part not in PARTS:
            raise InvalidInputError(f"part must be one of {PARTS}, got {part!r}")
        self.policy = policy
        self.tracker = tracker
        self.part = part

    def condition(self, x) -> GaussianMixture:
        """The product mixture for one state (unbatched) or a batch ``(N, Dx)``."""
        cond = self.policy.condition(x)
        if cond.means.shape[-1] != self.tracker.dim:
            raise InvalidInputError(
                f"the tracker acts in {self.tracker.dim} dimensions, the policy in {cond.means.shape[-1]}"
            )
        return cond.moment_matched(self.part).product(self.tracker.mean(x), self.tracker.covariance)

    def predict(self, X) -> np.ndarray:
        """Mean action of the product mixture."""
        return self.condition(X).mean()

    def sample(self, X, rng=None) -> np.ndarray:
        """One action per state from the product mixture."""
        rng = np.random.default_rng(rng)
        mix = self.condition(X)
        if not mix.batch_shape:
            return mix.sample(1, rng)[0]
        return np.stack([mix[b].sample(1, rng)[0] for b in range(len(mix))])

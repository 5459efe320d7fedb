r"""A collision-aware execution layer: joint-velocity commands filtered by a velocity damper on FCL clearances.

The learned task-space policy sees the cup pose only; the arm's links, the hand and the
cup's rim do not appear in its state. The robot knows its own geometry, though: the
python-fcl world (:class:`~robot.panda.collision.CollisionWorld`, also the query NLP's
model) gives every pair's signed distance ``d_k(q)`` and, from its witness points, the
gradient ``g_k(q) = ∂d_k/∂q`` (the collision module's docstring). Each pair closer than
the influence distance ``d_i`` gets the velocity-damper inequality (Faverjon &
Tournassoud 1987; a first-order control barrier function of ``h_k = d_k − d_s``)

.. math::
    g_k(q)\, \dot q \;\ge\; -\xi\, \frac{d_k - d_s}{d_i - d_s}, \qquad d_k(q) < d_i,

which lets a pair approach at most at the rate ``ξ (d − d_s)/(d_i − d_s)``, so the
clearance decays at most exponentially toward the safety distance ``d_s`` and never
crosses it in continuous time (a pair already inside ``d_s`` is pushed out). With the
explicit step ``q⁺ = q + dt q̇`` it stays positive to first order while
``dt ξ/(d_i − d_s) < 1`` (checked by the constructor).

The executed command is the nearest admissible one to the nominal ``u`` (the IK layer's
``q̇``) in the metric ``H = JᵀJ + ε I``,

.. math::
    \dot q = \arg\min_{x}\ \tfrac12 (x - u)^\top H (x - u)
    \quad\text{s.t.}\quad G x \ge h,
    \qquad G = [g_k]_{d_k < d_i},\ h_k = -\xi \frac{d_k - d_s}{d_i - d_s},

with ``J`` the task Jacobian the policy commands (the cup pose and tilt, 6 × 7; ``J = 0``
for a joint-space policy, ``H = ε I``): changes that leave the task velocity alone (the
null space) cost only ``ε``, so a learned twist that would bring a link into a wall is
first deflected in the null space, and only then slowed or bent in task space. The QP is
solved through its dual, a non-negative least-squares problem on the few active pairs:
``x = u + H⁻¹Gᵀλ`` with

.. math::
    \lambda = \arg\min_{\lambda \ge 0}\ \tfrac12 \lambda^\top (G H^{-1} G^\top + \delta I) \lambda
              + \lambda^\top (G u - h),

``δ`` a small regularisation that makes conflicting constraints soft (their violation is
``δ λ``) instead of infeasible. A command that already satisfies every inequality is
returned unchanged, so the filter is the identity away from the obstacles.

The active pairs come from the batched oriented-box broad phase with the boxes inflated by
``d_i`` (:meth:`BatchCollisionCheck.candidates`), then FCL's distance on those pairs only.
The filter is a pure function of ``(q, u, J)``: the MuJoCo rollout and the kinematic
planning model execute it identically (both through ``PandaWorld.executable``); it uses
neither MuJoCo nor the teacher.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from models.errors import InvalidInputError

from .batch_collision import BatchCollisionCheck
from .collision import CollisionWorld

__all__ = ["ClearanceBarrier"]


class ClearanceBarrier:
    """Velocity-damper filter of joint-velocity commands on the FCL clearances (see the module docstring).

    Not thread-safe (it uses the world's FCL objects and pinocchio data).

    Args:
        world: the task's collision world (all of its pairs are constrained).
        safety: ``d_s`` (m), the clearance the damper converges to.
        influence: ``d_i`` (m), pairs closer than this are constrained (``> d_s``).
        rate: ``ξ`` (m/s), the approach speed allowed at ``d = d_i``.
        dt: the control period the command is held for; ``dt ξ/(d_i − d_s) < 1`` is required.
        null_weight: ``ε`` of the metric ``H = JᵀJ + ε I`` (rad⁻² s², > 0).
        regularization: ``δ`` of the dual (> 0).
    """

    def __init__(self, world: CollisionWorld, *, safety: float, influence: float, rate: float, dt: float,
                 null_weight: float = 1e-2, regularization: float = 1e-8) -> None:
        if not isinstance(world, CollisionWorld):
            raise InvalidInputError(f"ClearanceBarrier needs a CollisionWorld, got {type(world).__name__}")
        for name, value in (("safety", safety), ("rate", rate), ("dt", dt)):
            if not (np.isfinite(value) and value >= 0):
                raise InvalidInputError(f"{name} must be finite and >= 0, got {value!r}")
        for name, value in (("null_weight", null_weight), ("regularization", regularization)):
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be finite and > 0, got {value!r}")
        if not (np.isfinite(influence) and influence > safety):
            raise InvalidInputError(f"influence must be finite and > safety = {safety}, got {influence!r}")
        if dt * rate / (influence - safety) >= 1:
            raise InvalidInputError(
                f"dt·rate/(influence − safety) = {dt * rate / (influence - safety):.3g} must be < 1: "
                "one step could cross the safety distance")
        self.world = world
        self.check = BatchCollisionCheck(world)
        self.safety, self.influence, self.rate = float(safety), float(influence), float(rate)
        self.dt = float(dt)
        self.null_weight, self.regularization = float(null_weight), float(regularization)
        self.nq = int(world.panda.nq)

    @classmethod
    def for_task(cls, task, world: CollisionWorld, *, safety: float | None = None, reach: float = 0.04,
                 rate: float = 0.2, **options) -> ClearanceBarrier:
        """The barrier of a task: ``d_s = safety`` (default half its collision margin), ``d_i = d_s + reach``,
        ``ξ = rate`` and its ``dt``; other options go to the constructor."""
        safety = task.tolerances.collision_margin / 2 if safety is None else float(safety)
        return cls(world, safety=safety, influence=safety + reach, rate=rate, dt=task.dt, **options)

    def constraints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pairs (m,), G (m, 7), h (m,))`` of the pairs within the influence distance at ``q`` (7,).

        Rows whose gradient is undefined (coinciding witness points) are left out.
        """
        q = np.asarray(q, dtype=float).reshape(1, self.nq)
        near = np.flatnonzero(self.check.candidates(*self.check.poses(q), inflate=self.influence)[0])
        _, pairs, G, h = self._constraints(q, [near])
        return pairs, G, h

    def _constraints(self, Q: np.ndarray, near: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(row, pairs, G, h)`` of the rows of ``Q`` ``(N, 7)``, each with its candidate pairs ``near[i]``: the
        pairs within the influence distance with a defined gradient, row by row (``row``: their row of ``Q``)."""
        row, d, G = self.world.batch_pair_distances_and_jacobian(Q, near)
        pairs = np.concatenate(near).astype(int) if len(row) else np.zeros(0, dtype=int)
        keep = (d < self.influence) & np.any(G != 0, axis=1)
        d = d[keep]
        h = -self.rate * (d - self.safety) / (self.influence - self.safety)
        return row[keep], pairs[keep], G[keep], h

    def filter(self, Q, U, J=None) -> np.ndarray:
        """``(N, 7)`` admissible commands nearest to ``U`` ``(N, 7)`` at ``Q`` ``(N, 7)`` (the module's QP).

        Args:
            Q: configurations.
            U: nominal joint-velocity commands.
            J: ``(N, m, 7)`` task Jacobians of the metric (default: none, ``H = ε I``).
        """
        Q, U = np.asarray(Q, dtype=float), np.asarray(U, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq or U.shape != Q.shape:
            raise InvalidInputError(f"filter: Q and U must be (N, {self.nq}) arrays, got {Q.shape} and {U.shape}")
        if J is not None and (np.ndim(J) != 3 or np.shape(J)[0] != len(Q) or np.shape(J)[2] != self.nq):
            raise InvalidInputError(f"filter: J must be (N, m, {self.nq}), got {np.shape(J)}")
        out = U.copy()
        if len(Q) == 0 or not np.all(np.isfinite(U)):
            return out
        near = self.check.candidates(*self.check.poses(Q), inflate=self.influence)
        rows = np.flatnonzero(near.any(axis=1))
        if len(rows) == 0:
            return out
        row, _, G, h = self._constraints(Q[rows], [np.flatnonzero(near[i]) for i in rows])
        bounds = np.searchsorted(row, np.arange(len(rows) + 1))  # each row's block of the kept pairs
        for r, i in enumerate(rows):
            a, b = bounds[r], bounds[r + 1]
            if a == b or np.all(G[a:b] @ U[i] >= h[a:b]):
                continue
            H = self.null_weight * np.eye(self.nq)
            if J is not None:
                H += J[i].T @ J[i]
            out[i] = self.solve(U[i], H, G[a:b], h[a:b])
        return out

    def solve(self, u: np.ndarray, H: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray:
        """``argmin ½(x − u)ᵀH(x − u)`` s.t. ``G x ≥ h``, by the dual NNLS of the module docstring."""
        HiGt = np.linalg.solve(H, G.T)
        M = G @ HiGt + self.regularization * np.eye(len(h))
        L = np.linalg.cholesky(M)
        lam, _ = nnls(L.T, -np.linalg.solve(L, G @ u - h))
        return u + HiGt @ lam

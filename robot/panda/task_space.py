r"""The Panda's task-space policy: cup-pose features, their Jacobian, and the IK layer.

A joint-space policy ``p(q̇ | q)`` generalises only near the demonstrated
configurations. The task-space representation learns ``p(v | φ)`` instead, on
the cup's pose features

.. math::
    \varphi(q) = \big(p_x, p_y, p_z, \psi\big), \qquad
    \psi = \operatorname{atan2}(R_{21}, R_{11})

(the cup centre and the heading of the cup frame's x-axis, the approach
direction; ``R`` is the cup frame's rotation, 1-based indices), with actions
the feature velocities ``v = J_φ(q) q̇``. The cup's two tilt components
``r(q) = (R_{13}, R_{23})`` (the horizontal part of the cup axis; zero when
upright) are not learned: the IK layer holds them at zero.

**IK layer** (damped least squares with a null-space posture): with the
stacked Jacobian ``J = [J_φ; J_r]`` (6 × 7) and the task velocity
``ẏ* = (v, −k_r r(q))``,

.. math::
    \dot q = J^\top (J J^\top + \lambda^2 I)^{-1} \dot y^*
           + \big(I - J^{+} J\big)\, k_n (q_n - q),

where ``J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹`` and ``q_n`` is the posture (the target
configuration). With a :class:`~robot.panda.clearance_barrier.ClearanceBarrier` the
command is then filtered on the robot's own FCL clearances (its metric ``JᵀJ + εI``
deflects in the null space first). The yaw error is not wrapped: ψ ∈ (−π, π], and the task's
headings stay away from ±π.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.errors import InvalidInputError

from .kinematics import symbolic_fk
from .model import HAND_FRAME

__all__ = ["FEATURE_NAMES", "CupFeatures", "TaskSpacePolicy", "to_task_space"]

#: Names of the task-space state's coordinates.
FEATURE_NAMES = ("cup_x", "cup_y", "cup_z", "cup_yaw")


class CupFeatures:
    """``φ(q)`` (4), the tilt residual ``r(q)`` (2) and ``J = ∂(φ, r)/∂q`` (6 × 7) of the cup frame.

    Args:
        panda: the loaded Panda (:func:`robot.panda.load_panda`).
        cup_placement: the cup frame in the hand frame (``task.cup.placement``).

    Attributes:
        function: ``casadi.Function`` ``q (7) -> φ (4)``, for symbolic use (the query NLP).
    """

    dim = len(FEATURE_NAMES)

    def __init__(self, panda, cup_placement):
        fk = symbolic_fk(panda, HAND_FRAME, cup_placement)
        q = ca.SX.sym("q", panda.nq)
        p, R = fk(q)
        phi = ca.vertcat(p, ca.atan2(R[1, 0], R[0, 0]))
        r = ca.vertcat(R[0, 2], R[1, 2])
        y = ca.vertcat(phi, r)
        self.nq = int(panda.nq)
        self.function = ca.Function("cup_features", [q], [phi], ["q"], ["phi"], {"cse": True})
        self._with_jacobian = ca.Function("cup_features_jacobian", [q], [phi, r, ca.jacobian(y, q)],
                                          {"cse": True})
        self._maps: dict[int, ca.Function] = {}
        self._jacobian_maps: dict[int, ca.Function] = {}

    def _configurations(self, Q) -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq or not np.all(np.isfinite(Q)):
            raise InvalidInputError(f"configurations must be a finite (N, {self.nq}) array, got shape {Q.shape}")
        return Q

    def __call__(self, Q) -> np.ndarray:
        """``(N, 4)`` features of ``(N, 7)`` configurations."""
        Q = self._configurations(Q)
        n = len(Q)
        if n not in self._maps:
            self._maps[n] = self.function.map(n)
        return np.array(self._maps[n](Q.T)).T.reshape(n, self.dim)

    def evaluate(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(φ (4,), r (2,), J (6, 7))`` at one configuration."""
        phi, r, J = self.evaluate_batch(np.asarray(q, dtype=float).reshape(1, self.nq))
        return phi[0], r[0], J[0]

    def evaluate_batch(self, Q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Φ (N, 4), r (N, 2), J (N, 6, 7))`` at the ``(N, 7)`` configurations ``Q`` (one CasADi map)."""
        Q = self._configurations(Q)
        n = len(Q)
        if n not in self._jacobian_maps:
            self._jacobian_maps[n] = self._with_jacobian.map(n)
        phi, r, J = self._jacobian_maps[n](Q.T)
        # the map stacks the (6, 7) Jacobians side by side: (6, 7 n)
        return (phi.full().T.reshape(n, self.dim), r.full().T.reshape(n, 2),
                J.full().reshape(6, n, self.nq).swapaxes(0, 1))

    def velocities(self, Q, U) -> np.ndarray:
        """``(N, 4)`` feature velocities ``J_φ(q_t) u_t`` of joint velocities ``U`` at ``Q``."""
        Q = self._configurations(Q)
        U = np.asarray(U, dtype=float)
        if U.shape != Q.shape:
            raise InvalidInputError(f"velocities: U must have the shape of Q {Q.shape}, got {U.shape}")
        J = self.evaluate_batch(Q)[2][:, : self.dim]
        return (J @ U[:, :, None])[..., 0].reshape(len(Q), self.dim)


class TaskSpacePolicy:
    """A joint-velocity policy from a task-space one, through the damped-least-squares IK layer.

    Implements the rollout's ``Policy`` protocol (``predict``, ``sample`` on
    ``(N, 7)`` configurations). See the module docstring for the formula.

    Args:
        policy: anything with ``predict(Φ)`` / ``sample(Φ, rng)`` on ``(N, 4)`` features.
        features: the :class:`CupFeatures`.
        posture: ``(7,)`` null-space posture ``q_n``.
        damping: ``λ`` of the damped least squares.
        tilt_gain: ``k_r`` (1/s) of the tilt hold.
        posture_gain: ``k_n`` (1/s) of the null-space pull.
        barrier: an optional :class:`~robot.panda.clearance_barrier.ClearanceBarrier` filtering the command.
    """

    def __init__(self, policy, features: CupFeatures, posture, *, damping: float = 0.02,
                 tilt_gain: float = 5.0, posture_gain: float = 1.0, barrier=None):
        posture = np.asarray(posture, dtype=float)
        if posture.shape != (features.nq,) or not np.all(np.isfinite(posture)):
            raise InvalidInputError(f"posture must be {features.nq} finite joint angles, got {posture.tolist()}")
        for name, value in (("damping", damping), ("tilt_gain", tilt_gain), ("posture_gain", posture_gain)):
            if not (np.isfinite(value) and value >= 0):
                raise InvalidInputError(f"{name} must be finite and >= 0, got {value!r}")
        self.policy = policy
        self.features = features
        self.posture = posture
        self.damping = float(damping)
        self.tilt_gain = float(tilt_gain)
        self.posture_gain = float(posture_gain)
        self.barrier = barrier

    def joint_velocity(self, q, v) -> np.ndarray:
        """``q̇`` (7,) realising the feature velocity ``v`` (4,) at ``q`` while holding the cup upright."""
        q = np.asarray(q, dtype=float).reshape(1, self.features.nq)
        _, r, J = self.features.evaluate_batch(q)
        return self.joint_velocities(q, np.asarray(v, dtype=float).reshape(1, -1), r, J)[0]

    def joint_velocities(self, Q, V, r, J) -> np.ndarray:
        """``(N, 7)`` joint velocities realising ``V`` ``(N, 4)`` at ``Q``, given ``r (N, 2)`` and ``J (N, 6, 7)``
        of :meth:`CupFeatures.evaluate_batch` at ``Q`` (the module docstring's formula, row by row)."""
        V = np.asarray(V, dtype=float)
        n, m, nq = len(Q), J.shape[1], self.features.nq
        if V.shape != (n, self.features.dim):
            raise InvalidInputError(
                f"the task-space policy must return ({n}, {self.features.dim}) cup-pose velocities, got {V.shape}")
        target = np.concatenate([V, -self.tilt_gain * r], axis=1)
        Jt = J.swapaxes(-1, -2)
        JJt = J @ Jt + self.damping ** 2 * np.eye(m)
        pinv = Jt @ np.linalg.solve(JJt, np.broadcast_to(np.eye(m), (n, m, m)))
        null = np.eye(nq) - pinv @ J
        posture = self.posture_gain * (self.posture - Q)
        U = (pinv @ target[:, :, None] + null @ posture[:, :, None])[..., 0].reshape(n, nq)
        return U if self.barrier is None else self.barrier.filter(Q, U, J)

    def predict(self, Q) -> np.ndarray:
        Q = self.features._configurations(Q)
        Phi, r, J = self.features.evaluate_batch(Q)
        return self.joint_velocities(Q, self.policy.predict(Phi), r, J)

    def sample(self, Q, rng) -> np.ndarray:
        Q = self.features._configurations(Q)
        Phi, r, J = self.features.evaluate_batch(Q)
        return self.joint_velocities(Q, self.policy.sample(Phi, rng), r, J)


def to_task_space(demonstration, features: CupFeatures):
    """The demonstration with states ``φ(q_t)`` and actions ``J_φ(q_t) q̇_t`` (its ``start`` stays ``q_0``)."""
    from robot.demonstration import Demonstration

    d = demonstration
    info = dict(d.info)
    info["policy_space"] = "task"
    return Demonstration(states=features(d.states), actions=features.velocities(d.states, d.actions),
                         start=d.start, dt=d.dt, reached=d.reached, info=info)

"""Symbolic (CasADi) forward kinematics of the Panda, the cup frame and the cup's tilt.

The forward kinematics is rebuilt from the pinocchio model (this pinocchio
has no ``pinocchio.casadi``): for every joint ``i`` with parent ``λ(i)``

    ᵒMᵢ(q) = ᵒM_λ(i)(q) · ᴾMᵢ · M_axis(q_i),        ᵒM_f(q) = ᵒM_{j(f)}(q) · ʲM_f

with ``ᴾMᵢ`` = ``model.jointPlacements[i]``, ``M_axis`` the revolute joint's
rotation about its axis (the Panda's joints are all ``RZ``) and ``ʲM_f`` =
``frame.placement``. It matches ``pinocchio.updateFramePlacements`` to
machine precision.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np
import pinocchio as pin

from models.errors import InvalidInputError, SolverError

from .model import HAND_FRAME, PandaModel

__all__ = [
    "IKResult",
    "frame_pose",
    "solve_cup_ik",
    "symbolic_fk",
    "tilt",
    "tilt_versine",
]

_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def _se3_to_dm(M: pin.SE3) -> tuple[ca.DM, ca.DM]:
    return ca.DM(np.asarray(M.rotation)), ca.DM(np.asarray(M.translation).reshape(3, 1))


def _axis_rotation(axis: int, q: ca.SX) -> ca.SX:
    c, s = ca.cos(q), ca.sin(q)
    if axis == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def symbolic_fk(panda: PandaModel, frame_name: str = HAND_FRAME, offset: pin.SE3 | None = None) -> ca.Function:
    """CasADi forward kinematics of one frame, optionally composed with a fixed offset.

    Args:
        panda: the loaded Panda (:func:`robot.panda.load_panda`).
        frame_name: a frame of ``panda.model`` (default the hand).
        offset: a fixed placement ``ᶠM_c`` of a child frame ``c`` (e.g. the
            cup) in ``frame_name``; the function then returns ``ᵒM_f ᶠM_c``.

    Returns:
        ``casadi.Function`` ``q (7) -> (position (3), rotation (3x3))`` in the
        world frame, inputs ``["q"]``, outputs ``["p", "R"]``.

    Raises:
        InvalidInputError: unknown frame or a joint type other than RX/RY/RZ.
    """
    model = panda.model
    if not model.existFrame(frame_name):
        raise InvalidInputError(f"symbolic_fk: frame {frame_name!r} is not in the Panda model")
    frame = model.frames[model.getFrameId(frame_name)]
    q = ca.SX.sym("q", model.nq)
    # Joints on the path from the universe to the frame's parent joint.
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    R, p = ca.SX.eye(3), ca.SX.zeros(3, 1)
    for j in reversed(chain):
        shortname = model.joints[j].shortname()
        if shortname not in _AXES:
            raise InvalidInputError(f"symbolic_fk: joint {model.names[j]!r} of type {shortname} is not supported")
        Rj, pj = _se3_to_dm(model.jointPlacements[j])
        p = p + R @ pj
        R = R @ Rj @ _axis_rotation(_AXES[shortname], q[model.idx_qs[j]])
    placement = frame.placement if offset is None else frame.placement * offset
    Rf, pf = _se3_to_dm(placement)
    p = p + R @ pf
    R = R @ Rf
    name = f"fk_{frame_name}" if offset is None else f"fk_{frame_name}_offset"
    return ca.Function(name, [q], [p, R], ["q"], ["p", "R"], {"cse": True})


def frame_pose(
    panda: PandaModel, q: np.ndarray, frame_name: str = HAND_FRAME, offset: pin.SE3 | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Numeric counterpart of :func:`symbolic_fk` computed by pinocchio.

    Returns:
        ``(position (3,), rotation (3, 3))`` of ``ᵒM_f(q) ᶠM_c`` in the world frame.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (panda.nq,) or not np.all(np.isfinite(q)):
        raise InvalidInputError(f"frame_pose: q must be {panda.nq} finite numbers, got shape {q.shape}")
    data = panda.create_data()
    fid = panda.frame_id(frame_name)
    pin.forwardKinematics(panda.model, data, q)
    M = pin.updateFramePlacement(panda.model, data, fid)
    if offset is not None:
        M = M * offset
    return np.array(M.translation), np.array(M.rotation)


def _backend(R: Any) -> tuple[Any, Any, Callable[[int, int], Any]]:
    """``(sqrt, atan2, entry)``: CasADi ops for CasADi matrices, numpy (batched) for anything else."""
    if isinstance(R, (ca.SX, ca.MX, ca.DM)):
        return ca.sqrt, ca.atan2, lambda i, j: R[i, j]
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise InvalidInputError(f"tilt: expected rotation matrices (..., 3, 3), got shape {R.shape}")
    return np.sqrt, np.arctan2, lambda i, j: R[..., i, j]


def tilt(R: Any) -> Any:
    """Angle between the frame's z-axis (the cup axis) and the world vertical.

    ``θ = atan2(√(R₁₃² + R₂₃²), R₃₃)`` ∈ [0, π], accurate near 0 and π
    (unlike ``arccos R₃₃``); yaw about the vertical does not change it.

    Args:
        R: a rotation matrix, CasADi (``SX``/``MX``/``DM``, 3x3) or numpy
            (``(..., 3, 3)``, batched).

    Returns:
        The tilt, of the same kind as ``R`` (numpy: shape ``R.shape[:-2]``).
        Its derivative is singular at θ = 0 (a square root); for a smooth
        upright cost in an optimiser use :func:`tilt_versine`.
    """
    sqrt, atan2, entry = _backend(R)
    return atan2(sqrt(entry(0, 2) ** 2 + entry(1, 2) ** 2), entry(2, 2))


def tilt_versine(R: Any) -> Any:
    """Smooth tilt measure ``1 − cos θ = 1 − R₃₃ = 2 sin²(θ/2)`` (≈ θ²/2 near upright).

    Works on the same inputs as :func:`tilt`.
    """
    _, _, entry = _backend(R)
    return 1.0 - entry(2, 2)


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_cup_ik`.

    Attributes:
        q: ``(7,)`` configuration found (best iterate even when not successful).
        success: position error, tilt and constraints within the requested tolerances.
        position_error: ``‖p(q) − p*‖`` (m).
        tilt: tilt of the cup frame at ``q`` (rad).
        status: IPOPT's return status.
    """

    q: np.ndarray
    success: bool
    position_error: float
    tilt: float
    status: str


def solve_cup_ik(
    fk: ca.Function,
    position: np.ndarray,
    q0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    yaw: float | None = None,
    max_tilt: float = 1e-3,
    position_tol: float = 1e-4,
    constraint: Callable[[ca.MX], ca.MX] | None = None,
    constraint_lower: float | np.ndarray = 0.0,
    regularisation: float = 1e-4,
) -> IKResult:
    """Upright-cup inverse kinematics by IPOPT.

    Solves ``min_q (1 − x̂(q)·(cos ψ, sin ψ, 0)) + ε ‖q − q0‖²`` subject to
    ``p(q) = p*``, ``lower ≤ q ≤ upper``, ``R₃₃(q) ≥ cos(max_tilt)`` and, when
    given, ``constraint(q) ≥ constraint_lower`` (e.g. collision distances
    from :class:`robot.panda.collision.CollisionCallback`, which needs the
    limited-memory Hessian used here).

    Args:
        fk: ``q -> (p, R)`` as returned by :func:`symbolic_fk` (the cup frame).
        position: ``(3,)`` target position ``p*`` of the frame.
        q0: ``(7,)`` initial guess and regularisation centre (clipped to the bounds).
        lower, upper: ``(7,)`` joint bounds.
        yaw: desired heading ψ of the frame's x-axis in the horizontal plane
            (``None``: free).
        max_tilt: tilt bound (rad).
        position_tol: success threshold on the position error (m).
        constraint: a map ``MX q -> MX g`` of extra inequality constraints.
        constraint_lower: lower bound(s) of ``g``.
        regularisation: weight ε of the pull towards ``q0``.

    Returns:
        :class:`IKResult`.

    Raises:
        SolverError: IPOPT raised instead of returning a status.
    """
    q0 = np.asarray(q0, dtype=float).reshape(-1)
    target = np.asarray(position, dtype=float).reshape(3)
    q = ca.MX.sym("q", q0.size)
    p, R = fk(q)
    cost = regularisation * ca.sumsqr(q - q0)
    if yaw is not None:
        cost += 1.0 - (R[0, 0] * np.cos(yaw) + R[1, 0] * np.sin(yaw))
    g = [p - target, R[2, 2]]
    lbg = [np.zeros(3), np.array([np.cos(max_tilt)])]
    ubg = [np.zeros(3), np.array([np.inf])]
    if constraint is not None:
        gc = constraint(q)
        g.append(gc)
        lbg.append(np.broadcast_to(np.asarray(constraint_lower, dtype=float), (gc.shape[0],)))
        ubg.append(np.full(gc.shape[0], np.inf))
    g = ca.vertcat(*g)
    lbg, ubg = np.concatenate(lbg), np.concatenate(ubg)
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 300,
        "ipopt.tol": 1e-10,
        "ipopt.hessian_approximation": "limited-memory",
    }
    solver = ca.nlpsol("cup_ik", "ipopt", {"x": q, "f": cost, "g": g}, opts)
    try:
        sol = solver(x0=np.clip(q0, lower, upper), lbx=lower, ubx=upper, lbg=lbg, ubg=ubg)
    except RuntimeError as exc:  # IPOPT raised (e.g. an evaluation error in a callback)
        raise SolverError(f"solve_cup_ik: IPOPT failed: {exc}") from exc
    q_star = np.array(sol["x"]).reshape(-1)
    p_star, R_star = (np.array(v) for v in fk(q_star))
    err = float(np.linalg.norm(p_star.reshape(-1) - target))
    th = float(tilt(R_star))
    ok = err <= position_tol and float(R_star[2, 2]) >= np.cos(max_tilt) - 1e-7  # IPOPT relaxes bounds slightly
    if constraint is not None:
        gval = np.array(ca.Function("g", [q], [g])(q_star)).reshape(-1)[4:]
        ok = ok and bool(np.all(gval >= lbg[4:] - 1e-6))
    return IKResult(q=q_star, success=ok, position_error=err, tilt=th, status=solver.stats()["return_status"])

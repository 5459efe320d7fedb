"""The simulated teacher of the Panda task: an upright, collision-free joint path executed in MuJoCo.

**Plan** (:meth:`PandaTeacher.plan`). The cup enters the box through the open
side ``s`` that faces the start's cup position (:func:`choose_side`), on the
straight segment from a pre-insertion point ``p_pre = p* + a n_s`` (``n_s`` the
side's outward normal, ``a`` far enough for the whole cup to be out of the
box, :func:`pre_insertion_point`) to the target ``p*``. Both parts are knot
sequences ``q_0 … q_K`` solving::

    min  Σ_k ‖q_{k+1} − q_k‖²
    s.t. |q_{k+1} − q_k| ≤ Δ                        (per-step joint motion)
         R₃₃(q) ≥ cos θ_plan at knots and midpoints  (cup upright, θ_plan < tilt tolerance)
         d_i(q) ≥ m + δ at knots and segment probes  (FCL signed distances, all pairs i)
         p(q_k) = p_pre + (k/M)(p* − p_pre)         (insertion knots only)
         lower ≤ q_k ≤ upper

by sequential convex programming with IPOPT (:class:`KnotOptimiser`):

* the *insertion* (:func:`insertion_path`, computed once per task and side)
  ends at the goal configuration ``q_goal`` (:func:`goal_configuration`);
  its first knot ``q_pre`` is free;
* the *approach* goes from the start (fixed) to ``q_pre`` (fixed), or to the
  first insertion knot ahead of the cup when the cup already is between
  ``p_pre`` and the box.

The knots are joined linearly, checked densely with FCL and the tilt, and
timed with a trapezoidal speed profile along the ∞-norm arc length (peak
joint speed ``speed``, :class:`JointPath`).

**Execution** (:meth:`PandaTeacher.demonstrate`). Every ``dt`` the servo
target is the reference one period ahead, ``q_ref(t + dt)``; the recorded
action is the command that produces it from the simulated state,
``u_t = (q_ref(t + dt) − q_t)/dt`` (the plant of :mod:`robot.panda.rollout`,
so replaying the actions reproduces the demonstration). A demonstration is
accepted only if MuJoCo saw no contact, the cup's tilt stayed within
tolerance at every recorded state, and the cup ends within the target
tolerance.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from models.errors import DemonstrationError, InfeasibleError, InvalidInputError, SolverError
from planner.constraints.numeric import NumericCallback
from robot.demonstration import Demonstration

from .collision import CollisionWorld
from .kinematics import solve_cup_ik, symbolic_fk
from .model import HAND_FRAME, PandaModel, load_panda
from .rollout import ArmSimulation, scene_for, start_violation, world_for

if TYPE_CHECKING:
    from robot.tasks.panda import PandaTask

__all__ = [
    "JointPath",
    "KnotOptimiser",
    "KnotResult",
    "PandaTeacher",
    "choose_side",
    "densify",
    "goal_configuration",
    "insertion_path",
    "pre_insertion_point",
]

_IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
#: Sides of the box the cup can enter through (it cannot come up through the floor).
_ENTRY_SIDES = ("-x", "+x", "-y", "+y", "+z")


# ----------------------------------------------------------------------------- geometry of the entry


def choose_side(task: PandaTask, cup_position: np.ndarray) -> str:
    """The open side whose face plane the cup is furthest in front of.

    With ``c`` the cavity centre, ``n_s`` the outward normal and ``h_s`` the
    cavity's half extent along it, the side maximising ``(p − c)·n_s − h_s``
    (the signed distance of ``p`` beyond the face plane) among the open sides
    other than the floor ``"-z"``.

    Raises:
        InfeasibleError: the box has no open side to enter through.
    """
    box = task.box
    sides = [s for s in box.open_sides if s in _ENTRY_SIDES]
    if not sides:
        raise InfeasibleError(f"the box has no open side to enter through (open sides: {list(box.open_sides)})")
    p = np.asarray(cup_position, dtype=float) - box.position
    return max(sides, key=lambda s: float(p @ box.outward_normal(s)) - _half_extent(task, s))


def _half_extent(task: PandaTask, side: str) -> float:
    axis = "xyz".index(side[1])
    return float(task.box.inner_size[axis]) / 2


def pre_insertion_point(task: PandaTask, side: str, clearance: float = 0.05) -> np.ndarray:
    """``p_pre = p* + a n_s``: the cup entirely outside face ``side``, ``clearance`` beyond it.

    ``a`` is the distance from the target to the face plane plus the wall
    thickness (the top and bottom plates overhang the open faces by it), plus
    the cup's extent along ``n_s`` (its radius for a side face, half its
    height for the top), plus ``clearance``.
    """
    n = task.box.outward_normal(side)
    to_face = _half_extent(task, side) - float((task.target.position - task.box.position) @ n)
    extent = task.cup.height / 2 if side == "+z" else task.cup.radius
    return task.target.position + (to_face + task.box.wall_thickness + extent + clearance) * n


@functools.lru_cache(maxsize=16)
def goal_configuration(task: PandaTask) -> np.ndarray:
    """The arm configuration holding the cup at the target (cached per task, read-only).

    ``task.target.configuration`` if given, otherwise an upright IK
    (:func:`robot.panda.kinematics.solve_cup_ik`) with heading
    ``task.target.yaw``: first without collisions from the initial start
    whose cup is nearest the target, then from that solution with clearance
    ``≥ collision_margin + 1 cm``.

    Raises:
        SolverError: no IK solution was found.
    """
    if task.target.configuration is not None:
        return task.target.configuration
    panda, world = load_panda(), world_for(task)
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    cups = np.array([task.cup_pose(q)[0] for q in task.starts])
    q0 = task.starts[int(np.argmin(np.linalg.norm(cups - task.target.position, axis=1)))]
    free = solve_cup_ik(fk, task.target.position, q0, panda.lower, panda.upper, yaw=task.target.yaw)
    distances = NumericCallback("goal_distances", 7, world.n_pairs, fun_and_jac=world.distances_and_jacobian)
    res = solve_cup_ik(
        fk, task.target.position, free.q, panda.lower, panda.upper, yaw=task.target.yaw,
        constraint=distances, constraint_lower=task.tolerances.collision_margin + 0.01,
    )
    if not res.success:
        raise SolverError(
            f"no goal configuration for the target {task.target.position.tolist()}: IK ended with "
            f"{res.status} (position error {res.position_error:.4f} m, tilt {res.tilt:.4f} rad)"
        )
    q = res.q.copy()
    q.setflags(write=False)
    return q


# ----------------------------------------------------------------------------- the path


@dataclass(frozen=True, eq=False)
class JointPath:
    """A joint path through knots, timed with a trapezoidal speed profile.

    With ``s`` the arc length ``Σ ‖q_{k+1} − q_k‖_∞`` (so ``‖dq/ds‖_∞ ≤ 1``),
    ``ṡ`` rises at ``accel`` to ``speed``, cruises and falls back to zero at
    the last knot; every joint speed stays ``≤ speed``.

    Attributes:
        knots: ``(K, 7)`` joint knots, the first the start and the last the goal.
        speed: peak joint speed (rad/s).
        accel: path acceleration (rad/s²).
        side: the box side entered through.
        insertion_start: index of the first knot of the straight insertion.
        info: planner statistics (JSON-serialisable).
    """

    knots: np.ndarray
    speed: float
    accel: float
    side: str
    insertion_start: int
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        knots = np.array(self.knots, dtype=float)
        keep = np.concatenate([[True], np.abs(np.diff(knots, axis=0)).max(axis=1) > 1e-12])
        knots = knots[keep]  # no zero-length segments
        knots.setflags(write=False)
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "insertion_start", int(np.cumsum(keep)[self.insertion_start] - 1))
        arc = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(knots, axis=0)).max(axis=1))])
        arc.setflags(write=False)
        object.__setattr__(self, "_arc", arc)

    @property
    def length(self) -> float:
        """Arc length ``L`` (rad)."""
        return float(self._arc[-1])

    @property
    def duration(self) -> float:
        """Time to traverse the path (s)."""
        L, v, a = self.length, self.speed, self.accel
        if L <= v * v / a:
            return 2.0 * math.sqrt(L / a)
        return L / v + v / a

    def arc_at(self, t: np.ndarray | float) -> np.ndarray:
        """Arc length reached at times ``t`` (clamped to ``[0, duration]``)."""
        L, a = self.length, self.accel
        T = self.duration
        v = min(self.speed, math.sqrt(L * a))  # peak speed (triangular profile for short paths)
        ta = v / a
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        s = np.where(t < ta, 0.5 * a * t**2, 0.5 * a * ta**2 + v * (t - ta))
        return np.where(t > T - ta, L - 0.5 * a * (T - t) ** 2, s)

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """The reference configuration(s) at time(s) ``t``: ``(7,)`` or ``(n, 7)``."""
        s = self.arc_at(t)
        return np.stack([np.interp(s, self._arc, self.knots[:, j]) for j in range(7)], axis=-1)

    def samples(self, resolution: float) -> np.ndarray:
        """``(n, 7)`` configurations along the path, at most ``resolution`` apart (∞-norm)."""
        return densify(self.knots, resolution)


def densify(knots: np.ndarray, resolution: float) -> np.ndarray:
    """``(n, 7)`` points on the polyline ``knots``, consecutive ones ≤ ``resolution`` apart (∞-norm)."""
    out = [knots[:1]]
    for a, b in zip(knots[:-1], knots[1:]):
        n = max(1, math.ceil(float(np.abs(b - a).max()) / resolution))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


# ----------------------------------------------------------------------------- knot optimisation


@dataclass(frozen=True, eq=False)
class KnotResult:
    """Outcome of :meth:`KnotOptimiser.optimise`.

    Attributes:
        knots: ``(K, 7)`` optimised knots.
        iterations: convex subproblems solved.
        rounds: dense checks made (probes moved or knots subdivided in between).
        penalty: final collision penalty weight ``μ``.
        min_distance: smallest FCL distance along the densely sampled path (m).
        max_tilt: largest cup tilt along the densely sampled path (rad).
    """

    knots: np.ndarray
    iterations: int
    rounds: int
    penalty: float
    min_distance: float
    max_tilt: float


#: Total violation ``Σ max(0, m + δ − d)`` (m) below which the knots and probes count as collision-free.
_FEASIBLE = 1e-4


@dataclass(frozen=True)
class _Subproblem:
    solver: ca.Function
    free: np.ndarray  # indices of the optimised knots
    segments: np.ndarray  # index k of every segment [q_k, q_k+1] with a free end (one probe each)
    n_slacks: int
    lbg: np.ndarray
    ubg: np.ndarray


class KnotOptimiser:
    """Smooth, upright, collision-free knot sequences by sequential convex programming (TrajOpt-like).

    Collisions are constrained at the free knots and at one *probe* per
    segment, ``q_k(τ) = (1 − τ_k) q_k + τ_k q_{k+1}`` (``τ_k = ½`` at first),
    so that a thin plate cannot slip between two knots unnoticed. At the
    current knots ``q̄`` the ``n_closest`` nearest pairs of every knot and
    probe are linearised (math.md §9) and their violation is penalised
    exactly with slacks ``s ≥ 0`` (an ℓ₁ penalty)::

        min  Σ_k ‖q_{k+1} − q_k‖² + μ Σ s
        s.t. d_i(x̄) + ∂d_i/∂q(x̄) (x − x̄) + s ≥ m + δ     for x = q_k and x = q_k(τ_k),
             ‖q_k − q̄_k‖_∞ ≤ r   (trust region),
             the tilt, step, cup-line and joint bounds of the module docstring (exact),
             the tilt bound also at every segment midpoint.

    A step is accepted when it lowers the merit ``Σ‖Δq‖² + μ Σ max(0, m + δ − d_i(x))``
    over *all* pairs (then ``r`` grows ×1.5), otherwise ``r`` is halved; when
    the merit stalls with a violation, ``μ`` grows ×10. The subproblems have
    an exact Hessian (symbolic forward kinematics) and are built once per
    knot layout. The first one (``μ = 0``, no trust region) projects the
    initial guess onto the upright (and cup-line) constraints.

    The converged path is checked densely with FCL (all pairs) and the cup
    tilt. If it fails, each failing segment's probe moves to its worst
    sample and the optimisation resumes; on the last round but one the
    knot spacing is halved instead.

    Args:
        task: the task.
        panda: the Panda model.
        world: the task's collision world.
        plan_tilt: ``θ_plan``, tilt bound at the knots and segment midpoints (rad).
        path_tilt: tilt allowed anywhere on the densely sampled path (rad).
        buffer: ``δ``, clearance added to the margin at knots and probes (m).
        max_step: ``Δ``, largest per-knot joint motion (rad).
        resolution: spacing of the dense path check (rad, ∞-norm).
        n_closest: pairs linearised per knot and per probe.
        max_iterations: subproblems per round.
        max_rounds: dense checks before giving up.
        max_seconds: wall-clock budget of one :meth:`optimise` (s); when it
            is spent the current path gets its dense check, and fails if it
            does not pass.
    """

    def __init__(
        self,
        task: PandaTask,
        panda: PandaModel,
        world: CollisionWorld,
        *,
        plan_tilt: float,
        path_tilt: float,
        buffer: float = 0.01,
        max_step: float = 0.25,
        resolution: float = 0.04,
        n_closest: int = 8,
        max_iterations: int = 20,
        max_rounds: int = 4,
        max_seconds: float = 20.0,
    ) -> None:
        self.task, self.panda, self.world = task, panda, world
        self.fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
        self._fk_many: dict[int, ca.Function] = {}
        self._subproblems: dict[tuple, _Subproblem] = {}
        self.margin = task.tolerances.collision_margin
        self.plan_tilt, self.path_tilt = float(plan_tilt), float(path_tilt)
        self.buffer, self.max_step, self.resolution = float(buffer), float(max_step), float(resolution)
        self.n_closest = min(int(n_closest), world.n_pairs)
        self.max_iterations, self.max_rounds = int(max_iterations), int(max_rounds)
        self.max_seconds = float(max_seconds)
        self.lower = np.asarray(panda.lower) + 1e-3
        self.upper = np.asarray(panda.upper) - 1e-3
        self.trust, self.max_trust = 0.2, 0.5
        self.penalty, self.max_penalty = 100.0, 1e5

    # ------------------------------------------------------------------ evaluation helpers

    def _fk_batch(self, n: int) -> ca.Function:
        f = self._fk_many.get(n)
        if f is None:
            f = self._fk_many[n] = self.fk.map(n)
        return f

    def tilts(self, Q: np.ndarray) -> np.ndarray:
        """Cup tilt ``(n,)`` at configurations ``Q`` ``(n, 7)`` (batched symbolic FK)."""
        n = len(Q)
        R = np.array(self._fk_batch(n)(Q.T)[1]).reshape(3, n, 3)  # columns 3k..3k+2 hold R_k
        return np.arctan2(np.hypot(R[0, :, 2], R[1, :, 2]), R[2, :, 2])

    def cup_positions(self, Q: np.ndarray) -> np.ndarray:
        """Cup centres ``(n, 3)`` at configurations ``Q`` ``(n, 7)``."""
        return np.array(self._fk_batch(len(Q))(Q.T)[0]).T

    def distances(self, Q: np.ndarray) -> np.ndarray:
        """FCL signed distances ``(n, n_pairs)`` at configurations ``Q``."""
        return np.array([self.world.distances(q) for q in Q])

    def _linearise(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances ``(n, n_pairs)`` and Jacobians ``(n, n_pairs, 7)`` at ``Q``."""
        d, J = zip(*(self.world.distances_and_jacobian(q) for q in Q))
        return np.array(d), np.array(J)

    def _points(self, sub: _Subproblem, knots: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The constrained configurations: free knots, then one probe per segment."""
        k = sub.segments
        probes = (1.0 - tau)[:, None] * knots[k] + tau[:, None] * knots[k + 1]
        return np.vstack([knots[sub.free], probes])

    def _merit(self, knots: np.ndarray, d: np.ndarray, mu: float) -> tuple[float, float]:
        """``(Σ‖Δq‖² + μ v, v)`` with ``v = Σ max(0, m + δ − d)`` over the constrained points' pairs."""
        violation = float(np.maximum(0.0, self.margin + self.buffer - d).sum())
        return float(np.sum(np.diff(knots, axis=0) ** 2)) + mu * violation, violation

    # ------------------------------------------------------------------ the convex subproblem

    def _subproblem(self, fixed: tuple[bool, ...], with_line: bool) -> _Subproblem:
        key = (fixed, with_line)
        if key in self._subproblems:
            return self._subproblems[key]
        K, P = len(fixed), self.n_closest
        free = np.flatnonzero(~np.asarray(fixed))
        segments = np.array([k for k in range(K - 1) if not (fixed[k] and fixed[k + 1])], dtype=int)
        F, G = len(free), len(segments)
        n = F + G  # constrained points
        Q, S = ca.SX.sym("Q", 7, F), ca.SX.sym("S", P, n)
        Qfix = ca.SX.sym("Qfix", 7, K - F)
        Xbar, Dbar, Jbar = ca.SX.sym("Xbar", 7, n), ca.SX.sym("Dbar", P, n), ca.SX.sym("Jbar", P, 7 * n)
        tau = ca.SX.sym("tau", G)
        line = ca.SX.sym("line", 3, F if with_line else 0)
        mu = ca.SX.sym("mu")
        cols, i_free, i_fixed = [], 0, 0
        for k in range(K):
            if fixed[k]:
                cols.append(Qfix[:, i_fixed])
                i_fixed += 1
            else:
                cols.append(Q[:, i_free])
                i_free += 1
        points = [Q[:, i] for i in range(F)]
        points += [(1 - tau[j]) * cols[k] + tau[j] * cols[k + 1] for j, k in enumerate(segments)]
        f = mu * ca.sum1(ca.vec(S))
        g, lbg, ubg = [], [], []
        cos_tilt = math.cos(self.plan_tilt)
        for k in segments:
            dq = cols[k + 1] - cols[k]
            f += ca.sumsqr(dq)
            g += [dq, self.fk(0.5 * (cols[k] + cols[k + 1]))[1][2, 2]]  # upright between knots too
            lbg += [np.full(7, -self.max_step), [cos_tilt]]
            ubg += [np.full(7, self.max_step), [np.inf]]
        for i in range(F):
            p, R = self.fk(Q[:, i])
            g.append(R[2, 2])
            lbg.append([cos_tilt])
            ubg.append([np.inf])
            if with_line:
                g.append(p - line[:, i])
                lbg.append(np.zeros(3))
                ubg.append(np.zeros(3))
        for j, x in enumerate(points):
            g.append(Dbar[:, j] + Jbar[:, 7 * j:7 * j + 7] @ (x - Xbar[:, j]) + S[:, j])
            lbg.append(np.full(P, self.margin + self.buffer))
            ubg.append(np.full(P, np.inf))
        x = ca.vertcat(ca.vec(Q), ca.vec(S))
        p = ca.vertcat(ca.vec(Qfix), ca.vec(Xbar), ca.vec(Dbar), ca.vec(Jbar), tau, ca.vec(line), mu)
        opts = dict(_IPOPT_QUIET)
        opts.update({"ipopt.max_iter": 200, "ipopt.tol": 1e-7, "ipopt.acceptable_tol": 1e-5})
        solver = ca.nlpsol("knot_subproblem", "ipopt", {"x": x, "p": p, "f": f, "g": ca.vertcat(*g)}, opts)
        sub = _Subproblem(solver, free, segments, n * P,
                          np.concatenate([np.ravel(v) for v in lbg]), np.concatenate([np.ravel(v) for v in ubg]))
        self._subproblems[key] = sub
        return sub

    def _solve_subproblem(
        self,
        sub: _Subproblem,
        knots: np.ndarray,
        fixed: np.ndarray,
        tau: np.ndarray,
        d: np.ndarray,
        J: np.ndarray,
        cup_line: np.ndarray | None,
        mu: float,
        trust: float,
    ) -> tuple[np.ndarray, bool]:
        """One subproblem linearised at ``knots``; returns ``(new knots (K, 7), solved)``."""
        free = sub.free
        P = self.n_closest
        n = len(d)
        xbar = self._points(sub, knots, tau)
        sel = np.argpartition(d, P - 1, axis=1)[:, :P] if P < d.shape[1] else np.tile(np.arange(P), (n, 1))
        dbar = np.take_along_axis(d, sel, axis=1)
        Jbar = J[np.arange(n)[:, None], sel]  # (n, P, 7)
        params = np.concatenate([
            knots[fixed].ravel(), xbar.ravel(), dbar.ravel(), Jbar.transpose(0, 2, 1).ravel(), tau,
            np.zeros(0) if cup_line is None else cup_line[free].ravel(), [mu],
        ])
        qbar = knots[free].ravel()
        lbq = np.maximum(np.tile(self.lower, len(free)), qbar - trust)
        ubq = np.minimum(np.tile(self.upper, len(free)), qbar + trust)
        try:
            sol = sub.solver(
                x0=np.concatenate([np.clip(qbar, lbq, ubq), np.maximum(0.0, self.margin + self.buffer - dbar).ravel()]),
                p=params,
                lbx=np.concatenate([lbq, np.zeros(sub.n_slacks)]),
                ubx=np.concatenate([ubq, np.full(sub.n_slacks, np.inf)]),
                lbg=sub.lbg, ubg=sub.ubg,
            )
        except RuntimeError as exc:
            raise SolverError(f"knot optimisation: IPOPT failed: {exc}") from exc
        solved = sub.solver.stats()["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        out = knots.copy()
        out[free] = np.array(sol["x"]).ravel()[:7 * len(free)].reshape(len(free), 7)
        return out, solved

    # ------------------------------------------------------------------ the SCP loop

    def optimise(
        self,
        guess: np.ndarray,
        fixed: np.ndarray,
        cup_line: np.ndarray | None = None,
        clearance_floor: np.ndarray | None = None,
    ) -> KnotResult:
        """Optimise ``guess`` (class docstring).

        Args:
            guess: ``(K, 7)`` initial knots.
            fixed: ``(K,)`` knots kept at their guess (at least one).
            cup_line: ``(K, 3)`` required cup centres (the knots are then never subdivided).
            clearance_floor: ``(n_pairs,)`` per-pair distance required on the
                dense path (default the margin ``m``; lower it for a start that
                is already closer than ``m``).

        Returns:
            :class:`KnotResult` whose dense path keeps every pair above its
            floor and the tilt within ``path_tilt`` (or within the tilt of the
            most tilted fixed knot, when larger).

        Raises:
            DemonstrationError: no such path was found.
            SolverError: IPOPT raised.
        """
        deadline = time.perf_counter() + self.max_seconds
        floor = np.full(self.world.n_pairs, self.margin) if clearance_floor is None else clearance_floor
        knots, fixed = np.array(guess, dtype=float), np.asarray(fixed, dtype=bool)
        # a fixed knot (the start) may be more tilted than path_tilt: the path may start as tilted as it is
        max_tilt = max(self.path_tilt, float(self.tilts(knots[fixed]).max()) + 1e-3)
        sub = self._subproblem(tuple(fixed.tolist()), cup_line is not None)
        tau = np.full(len(sub.segments), 0.5)
        d, J = self._linearise(self._points(sub, knots, tau))
        knots, _ = self._solve_subproblem(sub, knots, fixed, tau, d, J, cup_line, 0.0, np.inf)  # projection
        iterations, mu = 1, self.penalty
        for rounds in range(1, self.max_rounds + 1):
            d, J = self._linearise(self._points(sub, knots, tau))
            merit, violation = self._merit(knots, d, mu)
            trust = self.trust
            for _ in range(self.max_iterations):
                if time.perf_counter() > deadline:
                    break
                trial, solved = self._solve_subproblem(sub, knots, fixed, tau, d, J, cup_line, mu, trust)
                iterations += 1
                d_new, J_new = self._linearise(self._points(sub, trial, tau))
                merit_new, violation_new = self._merit(trial, d_new, mu)
                if solved and merit_new < merit:
                    gain = merit - merit_new
                    knots, d, J, merit, violation = trial, d_new, J_new, merit_new, violation_new
                    trust = min(1.5 * trust, self.max_trust)
                    stalled = gain <= 1e-2 * merit
                else:
                    trust *= 0.5
                    stalled = trust < 1e-2 or violation <= _FEASIBLE
                if stalled:
                    if violation <= _FEASIBLE or mu >= self.max_penalty:
                        break
                    mu *= 10.0
                    merit, violation = self._merit(knots, d, mu)
                    trust = self.trust
            # dense check of the whole path, every pair
            dense, owner, where = _samples(knots, self.resolution)
            D = self.distances(dense)
            tilts = self.tilts(dense)
            bad = (D < floor).any(axis=1) | (tilts > max_tilt)
            if not bad.any():
                return KnotResult(knots, iterations, rounds, mu, float(D.min()), float(tilts.max()))
            if rounds == self.max_rounds or time.perf_counter() > deadline:
                break
            if rounds == self.max_rounds - 1 and cup_line is None:
                knots, fixed = _subdivide(knots, fixed)
                sub = self._subproblem(tuple(fixed.tolist()), False)
                tau = np.full(len(sub.segments), 0.5)
                continue
            # move each failing segment's probe to its worst sample
            worst = np.minimum((D - floor).min(axis=1), max_tilt - tilts)
            index = {int(k): j for j, k in enumerate(sub.segments)}
            for k in np.unique(owner[bad]):
                if int(k) in index:
                    on = np.flatnonzero(owner == k)
                    tau[index[int(k)]] = where[on[np.argmin(worst[on])]]
        pair = int(np.argmin(D.min(axis=0) - floor))
        a, b = self.world.pairs[pair]
        raise DemonstrationError(
            f"no upright collision-free path found ({iterations} subproblems, {rounds} dense checks, "
            f"{self.max_seconds - deadline + time.perf_counter():.1f} s): "
            f"{a}–{b} comes to {D.min(axis=0)[pair]:.4f} m (needs {floor[pair]:.4f} m), "
            f"largest tilt {tilts.max():.3f} rad (allowed {max_tilt:.3f} rad)"
        )


def _samples(knots: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense samples of the polyline: ``(points (n, 7), segment of each, τ within it)``."""
    points, owner, where = [knots[:1]], [0], [0.0]
    for k, (a, b) in enumerate(zip(knots[:-1], knots[1:])):
        n = max(1, math.ceil(float(np.abs(b - a).max()) / resolution))
        t = np.arange(1, n + 1) / n
        points.append(a + t[:, None] * (b - a))
        owner += [k] * n
        where += t.tolist()
    return np.concatenate(points), np.array(owner), np.clip(np.array(where), 0.05, 0.95)


def _subdivide(knots: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert the midpoint of every segment (new knots are free)."""
    mid = 0.5 * (knots[:-1] + knots[1:])
    out = np.empty((2 * len(knots) - 1, 7))
    out[0::2], out[1::2] = knots, mid
    f = np.zeros(len(out), dtype=bool)
    f[0::2] = fixed
    return out, f


# ----------------------------------------------------------------------------- the teacher


def _optimiser(task: PandaTask, panda: PandaModel, world: CollisionWorld) -> KnotOptimiser:
    """The teacher's knot optimiser: knots within a third of the tilt tolerance, the path within half."""
    tol = task.tolerances.tilt
    return KnotOptimiser(task, panda, world, plan_tilt=tol / 3, path_tilt=tol / 2)


@functools.lru_cache(maxsize=16)
def insertion_path(task: PandaTask, side: str, n_knots: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The straight insertion through ``side``, ending at :func:`goal_configuration` (cached per task).

    The cup centres are ``p_pre + (k/M)(p* − p_pre)``, ``k = 0..M`` (:func:`pre_insertion_point`);
    the knots solve the module's knot problem with the last one fixed at ``q_goal``.

    Returns:
        ``(knots (M+1, 7), cup centres (M+1, 3))``, read-only.

    Raises:
        DemonstrationError: no upright collision-free insertion exists.
    """
    panda, world = load_panda(), world_for(task)
    goal = goal_configuration(task)
    p_pre, p_goal = pre_insertion_point(task, side), task.target.position
    line = p_pre + np.arange(n_knots + 1)[:, None] / n_knots * (p_goal - p_pre)
    fixed = np.zeros(n_knots + 1, dtype=bool)
    fixed[-1] = True
    res = _optimiser(task, panda, world).optimise(np.tile(goal, (n_knots + 1, 1)), fixed, cup_line=line)
    for a in (res.knots, line):
        a.setflags(write=False)
    return res.knots, line


class PandaTeacher:
    """Demonstrates the cup-in-the-box task from any feasible start.

    Args:
        task: the task.
        panda: the Panda model (default :func:`robot.panda.load_panda`).
        collision: the task's collision world (default a shared one per task).
        seed: seed of the command noise.
        noise: std of Gaussian noise added to each recorded joint-velocity
            command (rad/s); the reference tracking corrects the drift.
        speed: peak joint speed of the reference (rad/s).
        accel: acceleration of the reference along its arc (rad/s²).
        settle_steps: steps recorded after the goal tolerance is first met
            once the reference has ended.
    """

    def __init__(
        self,
        task: PandaTask,
        *,
        panda: PandaModel | None = None,
        collision: CollisionWorld | None = None,
        seed: int | None = None,
        noise: float = 0.0,
        speed: float = 0.6,
        accel: float = 1.5,
        settle_steps: int = 3,
    ) -> None:
        if getattr(task, "kind", None) != "panda":
            raise InvalidInputError(f"PandaTeacher needs a PandaTask, got {type(task).__name__}")
        if not (math.isfinite(noise) and noise >= 0):
            raise InvalidInputError(f"noise must be finite and >= 0, got {noise!r}")
        for name, value in (("speed", speed), ("accel", accel)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be finite and > 0, got {value!r}")
        if settle_steps < 0:
            raise InvalidInputError(f"settle_steps must be >= 0, got {settle_steps}")
        self.task = task
        self.panda = load_panda() if panda is None else panda
        self.world = world_for(task) if collision is None else collision
        self.noise, self.speed, self.accel = float(noise), float(speed), float(accel)
        self.settle_steps = int(settle_steps)
        self.rng = np.random.default_rng(seed)
        self.optimiser = _optimiser(task, self.panda, self.world)
        self.goal = goal_configuration(task)

    # ------------------------------------------------------------------ planning

    def insertion(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """The straight insertion through ``side``: ``(knots (M+1, 7), cup centres (M+1, 3))``.

        Computed once per task and side (:func:`insertion_path`).

        Raises:
            DemonstrationError: no upright collision-free insertion exists.
        """
        return insertion_path(self.task, side)

    def _check_start(self, start: np.ndarray) -> np.ndarray:
        q = np.asarray(start, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"start must be 7 finite joint angles, got {np.asarray(start).tolist()}")
        reason = start_violation(self.task, q, self.world)
        if reason is not None:
            raise InfeasibleError(f"start {np.round(q, 4).tolist()} is infeasible: {reason}")
        return q

    def plan(self, start: np.ndarray) -> JointPath:
        """The timed joint path the teacher would follow from ``start``.

        Raises:
            InvalidInputError: ``start`` is not 7 finite numbers.
            InfeasibleError: the start is outside the joint limits, tilted or in collision.
            DemonstrationError: no upright collision-free path was found.
        """
        q0 = self._check_start(start)
        return self._plan(q0)

    def _plan(self, q0: np.ndarray) -> JointPath:
        t0 = time.perf_counter()
        p0 = self.task.cup_pose(q0)[0]
        side = choose_side(self.task, p0)
        ins, line = self.insertion(side)
        # Enter the insertion at its first knot ahead of the cup (its first knot when the cup is outside p_pre).
        axis = line[-1] - line[0]
        progress = float((p0 - line[0]) @ axis) / float(axis @ axis)
        entry = int(np.clip(math.ceil(progress * (len(line) - 1) - 1e-9), 0, len(line) - 1))
        target = ins[entry]
        span = float(np.abs(target - q0).max())
        n = int(np.clip(math.ceil(span / (0.5 * self.optimiser.max_step)), 2, 40))
        guess = q0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (target - q0)
        fixed = np.zeros(n + 1, dtype=bool)
        fixed[[0, -1]] = True
        floor = np.minimum(self.optimiser.margin, self.world.distances(q0) - 1e-6)
        res = self.optimiser.optimise(guess, fixed, clearance_floor=floor)
        knots = np.vstack([res.knots, ins[entry + 1:]])
        return JointPath(
            knots=knots, speed=self.speed, accel=self.accel, side=side, insertion_start=len(res.knots) - 1,
            info={
                "side": side,
                "entry_knot": entry,
                "approach_knots": len(res.knots),
                "subproblems": res.iterations,
                "dense_checks": res.rounds,
                "penalty": res.penalty,
                "planned_min_distance": res.min_distance,
                "planned_max_tilt": res.max_tilt,
                "plan_seconds": time.perf_counter() - t0,
            },
        )

    # ------------------------------------------------------------------ execution

    def demonstrate(self, start: np.ndarray) -> Demonstration:
        """Plan from ``start``, execute the path in MuJoCo and record ``(q_t, u_t)`` every ``dt``.

        Raises:
            InvalidInputError: ``start`` is not 7 finite numbers.
            InfeasibleError: the start is outside the joint limits, tilted or in collision.
            DemonstrationError: no path was found, or in MuJoCo the arm touched
                something, the cup tilted beyond tolerance or missed the target.
        """
        q0 = self._check_start(start)
        path = self._plan(q0)
        task, dt = self.task, self.task.dt
        tol_tilt, tol_p = task.tolerances.tilt, task.tolerances.position
        sim = ArmSimulation(task, q0, scene_for(task))
        limit = np.asarray(self.panda.velocity_limit)
        n_ref = math.ceil(path.duration / dt - 1e-9)
        max_steps = n_ref + math.ceil(2.0 / dt)
        where = f"teacher demonstration from {np.round(q0, 4).tolist()} (entering through {path.side})"

        q = sim.q
        states, actions, tilts = [], [], []
        settled = -1
        for t in range(max_steps):
            th = sim.cup_tilt()
            if th > tol_tilt:
                raise DemonstrationError(f"{where}: the cup tilted {th:.3f} rad > {tol_tilt} rad at t = {t * dt:.2f} s")
            if settled < 0 and t >= n_ref and sim.cup_error() <= tol_p:
                settled = 0
            if settled > self.settle_steps:
                break
            if settled >= 0:
                settled += 1
            u = (path.at((t + 1) * dt) - q) / dt
            if self.noise > 0:
                u = u + self.noise * self.rng.standard_normal(7)
            u = np.clip(u, -limit, limit)
            u = (np.clip(q + dt * u, sim.lower, sim.upper) - q) / dt  # the command the servo receives
            states.append(q)
            actions.append(u)
            tilts.append(th)
            touched = sim.step_to(q + dt * u)
            q = sim.q
            if touched:
                raise DemonstrationError(
                    f"{where}: MuJoCo reported contact {', '.join('–'.join(c) for c in touched)} "
                    f"at t = {(t + 1) * dt:.2f} s"
                )
        else:
            raise DemonstrationError(
                f"{where}: the cup did not reach the target within {max_steps * dt:.1f} s "
                f"(final error {sim.cup_error():.4f} m > {tol_p} m)"
            )
        states_arr = np.array(states)
        final_error = sim.cup_error()
        return Demonstration(
            states=states_arr,
            actions=np.array(actions),
            start=q0,
            dt=dt,
            reached=bool(final_error <= tol_p and sim.cup_tilt() <= tol_tilt),
            info={
                "teacher": "panda",
                **path.info,
                "knots": path.knots.tolist(),
                "duration": path.duration,
                "final_state": q.tolist(),
                "final_cup_error": final_error,
                "max_tilt": float(max(tilts)),
                "min_clearance": float(min(self.world.min_distance(s) for s in states_arr)),
                "noise": self.noise,
                "speed": self.speed,
            },
        )

"""The knot optimiser of the Panda teacher: sequential convex programming with IPOPT on upright, collision-free knots."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from models.errors import SolverError

from robot.errors import DemonstrationError

from .collision import CollisionWorld
from .kinematics import symbolic_fk
from .model import HAND_FRAME, PandaModel

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["KnotOptimiser", "KnotResult"]


_IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}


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
             the tilt, step, cup-line and joint bounds of :mod:`robot.panda.teacher` (exact),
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

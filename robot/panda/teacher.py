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

The pieces: :mod:`robot.panda.insertion` (side, pre-insertion point, goal
configuration, insertion path), :mod:`robot.panda.knots` (the knot optimiser),
:mod:`robot.panda.path` (the timed joint path); their public names are
re-exported here.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from models.errors import InfeasibleError, InvalidInputError

from robot.errors import DemonstrationError
from robot.demonstration import Demonstration

from .collision import CollisionWorld
from .insertion import choose_side, goal_configuration, insertion_path, pre_insertion_point, teacher_optimiser
from .knots import KnotOptimiser, KnotResult
from .model import PandaModel, load_panda
from .path import JointPath, densify
from .rollout import ArmSimulation, scene_for, start_violation, world_for

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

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
        self.optimiser = teacher_optimiser(task, self.panda, self.world)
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

"""Arm starts drawn from the task's region of interest (cup poses), by upright IK.

One sampler serves the random strategy's starts and the held-out starts
(each with its own generator), so both live where ``p_sim`` puts the queries.
"""

from __future__ import annotations

import numpy as np

from models.errors import InfeasibleError
from planner.parallel import check_jobs, fork_map

from .kinematics import solve_cup_ik, symbolic_fk
from .model import HAND_FRAME, load_panda
from .task_space import CupFeatures

__all__ = ["RegionStartSampler", "UprightStartSolver"]

#: IK tilt bound of a sampled start (rad): well inside any tilt tolerance.
START_TILT = 0.02
#: Smallest :meth:`PandaWorld.feasibility_margin` of a sampled start.
START_MARGIN = 0.005
#: Joint-limit margin of a sampled start (rad).
LIMIT_MARGIN = 0.05


class UprightStartSolver:
    """An admissible upright start holding the cup at a given position and heading, by IK.

    An upright IK (:func:`robot.panda.kinematics.solve_cup_ik`, tilt ≤ :data:`START_TILT`)
    within the query region shrunk by :data:`LIMIT_MARGIN`, started from the
    initial start whose cup is nearest the position (plus 0.05 rad noise); the
    solution counts when the IK converged and its feasibility margin (limits,
    FCL clearance beyond the collision margin, tilt) is at least :data:`START_MARGIN`.
    Shared by the region sampler and the held-out generator of a task without a region.

    Args:
        task: the task.
        feasibility: ``q -> margin`` (``≥ 0`` iff admissible), e.g.
            :func:`robot.panda.feasibility.feasibility_margin` on the task's collision world.
        features: the :class:`robot.panda.task_space.CupFeatures`.
    """

    def __init__(self, task, feasibility, features):
        self.feasibility = feasibility
        self.fk = symbolic_fk(load_panda(), HAND_FRAME, task.cup.placement)
        self.initial = np.asarray(task.starts)
        self.initial_cups = features(self.initial)[:, :3]
        self.lower = task.low + LIMIT_MARGIN
        self.upper = task.high - LIMIT_MARGIN

    def solve(self, position, yaw: float, rng: np.random.Generator) -> np.ndarray | None:
        """The start for the cup at ``position`` with heading ``yaw``, or ``None`` (unreachable or infeasible)."""
        return self.solve_from(position, yaw, self.noise(rng))

    def noise(self, rng: np.random.Generator) -> np.ndarray:
        """The initial guess's noise of one solve: 0.05 rad on every joint."""
        return rng.normal(0.0, 0.05, self.initial.shape[1])

    def solve_from(self, position, yaw: float, noise: np.ndarray) -> np.ndarray | None:
        """:meth:`solve` with its initial-guess noise given: a pure function of its arguments."""
        near = int(np.argmin(np.linalg.norm(self.initial_cups - position, axis=1)))
        q0 = self.initial[near] + noise
        res = solve_cup_ik(self.fk, position, q0, self.lower, self.upper, yaw=float(yaw), max_tilt=START_TILT)
        if not res.success or self.feasibility(res.q) < START_MARGIN:
            return None
        return res.q


class RegionStartSampler:
    """Feasible starts whose cup pose ``φ(q)`` lies in ``task.region_of_interest``.

    A draw: a cup pose ``(p, ψ)`` uniform on the region and its
    :class:`UprightStartSolver` start, kept when there is one and ``φ(q)`` is in
    the region. Poses the arm cannot reach are redrawn, so the
    starts are uniform on the *reachable* part of the region.

    Args:
        task: the task (declaring ``region_of_interest``).
        feasibility: ``q -> margin`` (``≥ 0`` iff admissible), e.g.
            :func:`robot.panda.feasibility.feasibility_margin` on the task's collision world.
        features: the :class:`robot.panda.task_space.CupFeatures` (built when ``None``).
    """

    def __init__(self, task, feasibility, features=None):
        if task.region_of_interest is None:
            raise InfeasibleError(f"task {task.name!r} declares no region_of_interest")
        self.task = task
        self.features = CupFeatures(load_panda(), task.cup.placement) if features is None else features
        self.solver = UprightStartSolver(task, feasibility, self.features)
        self.region = task.region_of_interest

    def propose(self, rng: np.random.Generator) -> np.ndarray | None:
        """One draw: a feasible start, or ``None`` when this pose is not reachable."""
        return self._solve(self._draw(rng))

    def _draw(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The random part of a draw: the cup pose and the IK's initial-guess noise."""
        pose = self.region.sample(1, rng)[0]
        return pose, self.solver.noise(rng)

    def _solve(self, draw: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
        """The deterministic part of a draw: its start, or ``None``."""
        pose, noise = draw
        q = self.solver.solve_from(pose[:3], pose[3], noise)
        if q is None or not self.region.contains(self.features(q[None]), tol=1e-3)[0]:
            return None
        return q

    def sample(self, rng: np.random.Generator, max_draws: int = 500, accept=None) -> np.ndarray:
        """The first feasible draw (and, when given, ``accept(q)`` true).

        Raises:
            InfeasibleError: none in ``max_draws`` draws (the region holds no reachable, feasible start).
        """
        for _ in range(int(max_draws)):
            q = self.propose(rng)
            if q is not None and (accept is None or accept(q)):
                return q
        raise self._exhausted(max_draws)

    def _exhausted(self, max_draws: int) -> InfeasibleError:
        return InfeasibleError(
            f"task {self.task.name!r}: no feasible upright start with its cup pose in the region of "
            f"interest in {max_draws} draws; is the region reachable and free of obstacles?")

    def draws(self, rng: np.random.Generator, n: int, n_jobs: int = 1, max_draws: int = 500) -> np.ndarray:
        """``(n, 7)``: the starts of ``[self.sample(rng, max_draws) for _ in range(n)]``, and ``rng`` left in the
        same state, with the draws' IK solved on ``n_jobs`` processes (:func:`planner.parallel.fork_map`).

        The random numbers of a draw do not depend on whether it succeeds, so the draws are taken
        from ``rng`` in order, solved in chunks, and the first ``n`` successes kept; ``rng`` is put back
        to its state after the last draw used (the chunk's later draws are discarded).

        Raises:
            InfeasibleError: as :meth:`sample`.
        """
        n, n_jobs = int(n), check_jobs(n_jobs)
        out: list[np.ndarray] = []
        tries = total = 0
        while len(out) < n:
            # one draw at a time on one process; else as many as the acceptance so far says are needed (all
            # needed ones at first), at least one per process: the draws solved beyond the n-th success are wasted
            rate = len(out) / total if total else 1.0
            size = 1 if n_jobs == 1 else max(n_jobs, int(np.ceil((n - len(out)) / max(rate, 0.1))))
            drawn, states = [], []
            for _ in range(size):
                drawn.append(self._draw(rng))
                states.append(rng.bit_generator.state)
            for q, state in zip(fork_map(self._solve, drawn, n_jobs, what="region start draws"), states):
                tries, total = tries + 1, total + 1
                if q is not None:
                    out.append(q)
                    tries = 0
                    if len(out) == n:
                        rng.bit_generator.state = state
                        break
                elif tries >= max_draws:
                    raise self._exhausted(max_draws)
        return np.array(out, dtype=float).reshape(n, self.solver.initial.shape[1])


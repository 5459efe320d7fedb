"""The Panda task as seen by the active-learning loop: teacher, held-out evaluation, random starts, figures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import ActiveBGMMError, InfeasibleError, InvalidInputError, SolverError
from models.poe import LinearTracker
from planner.problems import Problem
from planner.world import World
from robot.units import IDENTITY
from robot.demonstration import Demonstration, Rollout
from robot.panda.task import HELD_OUT_N, HELD_OUT_SEED

from . import held_out_store
from .feasibility import feasibility_margin
from .held_out_store import held_out_cache_path, packaged_held_out_path  # noqa: F401  (re-exported)
from .kinematics import symbolic_fk
from .model import HAND_FRAME, load_panda
from .clearance_barrier import ClearanceBarrier
from .planning_model import ArmPlanningModel
from .problem import DEFAULTS, JOINT_COMPONENTS, panda_problem
from .rollout import rollout, scene_for, success_rate, world_for
from .starts import RegionStartSampler, UprightStartSolver
from .task_space import CupFeatures, TaskSpacePolicy, to_task_space
from .teacher import PandaTeacher, goal_configuration

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["HELD_OUT_SEED", "N_HELD_OUT", "PandaWorld", "held_out_cache_path", "render_queries"]

#: Number and seed of the held-out starts of a task that does not set ``[held_out]`` (one definition:
#: :data:`robot.panda.task.HELD_OUT_N`, :data:`robot.panda.task.HELD_OUT_SEED`).
N_HELD_OUT, HELD_OUT_SEED = HELD_OUT_N, HELD_OUT_SEED
#: Uniform samples drawn per batch by :meth:`PandaWorld.random_start`, and the most batches tried.
_BATCH = 4096
_MAX_BATCHES = 1000


class PandaWorld(World):
    """Everything the loop needs from the simulated Panda world (a :class:`planner.world.World`).

    With ``task.policy_space == "task"`` the loop learns ``p(v | φ)`` on the cup
    pose (:mod:`robot.panda.task_space`): :meth:`to_policy_space` maps a
    (joint-space) demonstration to features, :meth:`stabilizer` tracks the target pose, and
    :meth:`executable` wraps a learned policy in the IK layer for the rollouts.
    Starts (random, held-out) and queries are joint configurations in both spaces.

    Args:
        task: the task.
        seed: seeds the teacher's command noise.
        noise: std of the teacher's command noise (rad/s).
        barrier: filter the executed task-space commands with the FCL clearance barrier
            (:class:`robot.panda.clearance_barrier.ClearanceBarrier`, its :meth:`~ClearanceBarrier.for_task`
            settings), in the MuJoCo rollouts and the planning model alike.

    Attributes:
        defaults: the kind's BGMM and planner settings (:data:`robot.panda.problem.DEFAULTS`; a joint-space
            policy keeps :data:`~robot.panda.problem.JOINT_COMPONENTS`, the isotropic tracker, the ``auto`` stabilizer
            and one BGMM fit per refit).
        barrier: the :class:`~robot.panda.clearance_barrier.ClearanceBarrier` of :meth:`executable`, or ``None``.
        units: the identity (:data:`robot.units.IDENTITY`): joint angles and the cup pose are the robot's own units.
    """

    defaults = DEFAULTS
    units = IDENTITY

    def __init__(self, task: PandaTask, seed: int = 0, noise: float = 0.0, barrier: bool = True):
        self.task = task
        self.panda = load_panda()
        self.collision = world_for(task)
        self.teacher = PandaTeacher(task, panda=self.panda, collision=self.collision, seed=seed, noise=noise)
        self._fk = symbolic_fk(self.panda, HAND_FRAME, task.cup.placement)
        self._fk_batch = self._fk.map(_BATCH)
        self.features = CupFeatures(self.panda, task.cup.placement)
        self.policy_space = task.policy_space
        self.defaults = self.defaults_for(task)
        self._kinematic_model: ArmPlanningModel | None = None
        self.barrier = ClearanceBarrier.for_task(task, self.collision) if barrier else None
        self.sampler = (RegionStartSampler(task, self.feasibility_margin, self.features)
                        if task.region_of_interest is not None else None)

    @classmethod
    def defaults_for(cls, task) -> dict:
        """:data:`~robot.panda.problem.DEFAULTS`; a joint-space policy keeps
        :data:`~robot.panda.problem.JOINT_COMPONENTS`, the isotropic tracker, the ``auto`` stabilizer and one
        BGMM fit per refit, without the warm-started candidate."""
        if task.policy_space == "joint":
            return {**DEFAULTS, "n_components": JOINT_COMPONENTS, "tracker_axes": "isotropic", "stabilizer": "auto",
                    "fit_seeds": 1, "fit_warm": False}
        return DEFAULTS

    @property
    def dim(self) -> int:
        return 7

    def initial_starts(self) -> np.ndarray:
        return np.asarray(self.task.starts)

    def demonstrate(self, start) -> Demonstration:
        """The teacher's demonstration from ``start``, in joint space (the robot's own recording)."""
        return self.teacher.demonstrate(np.asarray(start, dtype=float))

    def to_policy_space(self, demonstration: Demonstration) -> Demonstration:
        """A joint-space demonstration as the policy learns it: itself, or in cup-pose features (task space)."""
        return to_task_space(demonstration, self.features) if self.policy_space == "task" else demonstration

    def goal_state(self) -> np.ndarray:
        """The goal in the policy's state: the goal configuration, or the target cup pose."""
        if self.policy_space == "task":
            return np.r_[self.task.target.position, self.task.target.yaw]
        return np.asarray(goal_configuration(self.task), dtype=float)

    def executable(self, policy):
        """``policy`` as a joint-velocity command: itself (joint space) or through the IK layer (task space),
        there filtered by :attr:`barrier` (the MuJoCo rollouts and the planning model both execute this)."""
        if self.policy_space == "task":
            return TaskSpacePolicy(policy, self.features, goal_configuration(self.task), barrier=self.barrier)
        return policy

    @staticmethod
    def state_clearance(task: PandaTask, Q: np.ndarray) -> np.ndarray:
        """``(N,)`` the smallest FCL signed distance (m) over the pairs of each configuration row of ``Q``
        (negative: penetrating), on the task's collision world (:func:`robot.panda.rollout.world_for`);
        recorded demonstrations are checked with it (:mod:`robot.session.demo_files`)."""
        world = world_for(task)
        return np.array([float(np.min(world.distances(q))) for q in np.atleast_2d(np.asarray(Q, dtype=float))])

    def planning_model(self) -> ArmPlanningModel:
        """The planning model of the loop's rollout strategies and monitor: :meth:`kinematic_model`."""
        return self.kinematic_model()

    def kinematic_model(self) -> ArmPlanningModel:
        """The task's kinematic rollout model (:class:`robot.panda.planning_model.ArmPlanningModel`), built once.

        It simulates a policy in this world's policy space (through :meth:`executable`) from
        joint configurations; its paths are in the policy's state (:meth:`to_policy_space`'s).
        """
        if self._kinematic_model is None:
            self._kinematic_model = ArmPlanningModel(
                self.task, self.collision, executable=self.executable,
                state=self.features if self.policy_space == "task" else None)
        return self._kinematic_model

    def query_problem(self, policy, **options) -> Problem:
        """The task's query problem for ``policy`` on this world's FCL world and exact check.

        :func:`robot.panda.problem.panda_problem`; options: ``beta``, ``limit_sigma``, ``upright_sigma``.
        """
        return panda_problem(self.task, policy, world=self, **options)

    # ------------------------------------------------------------------ feasibility

    def feasibility_margin(self, q) -> float:
        """``min(q − low, high − q, d_min(q) − m, θ_tol − θ(q))``: ``≥ 0`` iff ``q`` is an admissible start.

        ``[low, high]`` is the query region (inside the joint limits), ``d_min``
        the smallest FCL signed distance of all collision pairs, ``m`` the
        collision margin and ``θ`` the cup's tilt (units: rad and m mixed; only
        the sign is meaningful).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"feasibility_margin: q must be 7 finite joint angles, got {q.tolist()}")
        return feasibility_margin(self.task, self.collision, q)

    def _tilt_terms(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(√(R₁₃² + R₂₃²), R₃₃)`` of the cup frame for ``(n, 7)`` configurations."""
        n = len(Q)
        f = self._fk_batch if n == _BATCH else self._fk.map(n)
        R = np.array(f(Q.T)[1]).reshape(3, n, 3)
        return np.hypot(R[0, :, 2], R[1, :, 2]), R[2, :, 2]

    def random_start(self, rng: np.random.Generator) -> np.ndarray:
        """A uniformly random feasible start (the paper's random baseline).

        Rejection sampling: uniform configurations in the query region, kept
        when the cup is upright within tolerance (batched FK; about 0.4 % of
        the joint box for a 0.15 rad tolerance) and every collision pair is at
        least the margin apart (FCL). The first accepted sample is returned,
        so the result is uniform on the feasible set.

        With a declared ``region_of_interest`` the start is drawn from it
        instead (:class:`robot.panda.starts.RegionStartSampler`).
        """
        if self.sampler is not None:
            return self.sampler.sample(rng)
        return self.uniform_start(rng)

    def random_starts(self, rng: np.random.Generator, n: int, n_jobs: int = 1) -> np.ndarray:
        """``(n, 7)``: ``[self.random_start(rng) for _ in range(n)]`` and ``rng`` in the same state after; a
        region of interest's draws are solved on ``n_jobs`` processes (:meth:`RegionStartSampler.draws`)."""
        if self.sampler is not None:
            return self.sampler.draws(rng, n, n_jobs)
        return np.array([self.uniform_start(rng) for _ in range(int(n))]).reshape(int(n), 7)

    def uniform_start(self, rng: np.random.Generator) -> np.ndarray:
        """A start uniform on the feasible part of the whole query region (joint space), by rejection."""
        task = self.task
        margin = task.tolerances.collision_margin
        for _ in range(_MAX_BATCHES):
            Q = rng.uniform(task.low, task.high, (_BATCH, 7))
            upright = np.flatnonzero(np.arctan2(*self._tilt_terms(Q)) <= task.tolerances.tilt)
            for k in upright:
                if self.collision.is_collision_free(Q[k], margin):
                    return Q[k]
        raise InfeasibleError(
            f"random_start: no feasible configuration among {_MAX_BATCHES * _BATCH} uniform samples of the query region"
        )

    # ------------------------------------------------------------------ held-out starts

    def held_out_starts(self) -> np.ndarray:
        """A fixed set of ``task.held_out_n`` feasible starts from which the teacher succeeds.

        The package's own (:func:`~robot.panda.held_out_store.packaged_held_out_path`) where it ships them
        for this task; else generated once (:meth:`generate_held_out`, ~25 s), then cached in memory and on
        disk (:func:`~robot.panda.held_out_store.held_out_cache_path`, keyed by a hash of the task). A file
        read is re-checked with :meth:`feasibility_margin`.
        """
        return held_out_store.held_out_starts(self.task, self.feasibility_margin, self.generate_held_out)

    def generate_held_out(self, n: int | None = None, seed: int | None = None) -> np.ndarray:
        """Deterministically generate ``n`` held-out starts (default ``task.held_out_n``, ``task.held_out_seed``).

        With a declared ``region_of_interest``: draws of the region's sampler
        (:class:`robot.panda.starts.RegionStartSampler`, generator seeded with
        ``seed``) from which the teacher demonstrates successfully. Otherwise:

        Candidate cup positions are drawn in front of the box's open side
        faces (a side at random; 6–30 cm beyond its face plane; along the
        face from 15 cm past one edge to 15 cm past the other; heights from
        the cavity floor to 10 cm above the cavity top), with a heading
        towards the target ± 0.3 rad. Each is solved by the same upright IK
        as the region's starts (:class:`robot.panda.starts.UprightStartSolver`:
        tilt ≤ 0.02 rad, 0.05 rad inside the query region, feasibility margin
        ``≥ 5 mm``) and kept if the teacher demonstrates from it successfully.

        Raises:
            SolverError: fewer than ``n`` starts in ``100 n`` candidates.
        """
        task, box = self.task, self.task.box
        n = task.held_out_n if n is None else int(n)
        seed = task.held_out_seed if seed is None else int(seed)
        rng = np.random.default_rng(seed)
        if self.sampler is not None:
            return np.array([self.sampler.sample(rng, accept=self._teacher_succeeds) for _ in range(n)])
        solver = UprightStartSolver(task, self.feasibility_margin, self.features)
        sides = [s for s in box.open_sides if s[1] in "xy"]
        half = box.inner_size / 2
        out: list[np.ndarray] = []
        tried = 0
        while len(out) < n and tried < 100 * n:
            tried += 1
            side = sides[rng.integers(len(sides))]
            axis = "xyz".index(side[1])
            other = 1 - axis
            local = np.zeros(3)
            local[axis] = (1 if side[0] == "+" else -1) * (half[axis] + box.wall_thickness + task.cup.radius
                                                            + rng.uniform(0.06, 0.30))
            local[other] = rng.uniform(-half[other] - 0.15, half[other] + 0.15)
            local[2] = rng.uniform(-half[2] + task.cup.height / 2, half[2] + 0.10)
            p = box.position + box.rotation @ local
            to_target = task.target.position - p
            yaw = math.atan2(to_target[1], to_target[0]) + rng.uniform(-0.3, 0.3)
            q = solver.solve(p, yaw, rng)
            if q is not None and self._teacher_succeeds(q):
                out.append(q)
        if len(out) < n:
            raise SolverError(f"held-out generation found only {len(out)} of {n} starts in {tried} candidates")
        return np.array(out)

    def _teacher_succeeds(self, q: np.ndarray) -> bool:
        try:
            self.teacher.demonstrate(q)
        except ActiveBGMMError:
            return False
        return True

    # ------------------------------------------------------------------ policies

    def stabilizer(self) -> LinearTracker:
        """The LQR tracker toward :meth:`goal_state` (``x_{t+1} = x_t + dt u``, in the policy's space)."""
        return LinearTracker(self.goal_state(), self.task.dt)

    def success_rate(self, policy, starts=None) -> float:
        """Fraction of successful mean-action rollouts of ``policy`` from the held-out starts."""
        starts = self.held_out_starts() if starts is None else starts
        return success_rate(self.task, self.executable(policy), starts, mode="mean", world=self.collision)

    def rollout(self, policy, start, **kw) -> Rollout:
        """A MuJoCo rollout of ``policy`` (in the policy's space) from the joint configuration ``start``."""
        kw.setdefault("world", self.collision)
        return rollout(self.task, self.executable(policy), start, **kw)


# ----------------------------------------------------------------------------- figures


def _requested(learner: Any) -> np.ndarray:
    """The configurations a learner asked the teacher for (or, with none, its last planned queries)."""
    asked = list(getattr(learner, "demonstrated_from", []) or [])
    if not asked:
        results = getattr(learner, "results", None) or []
        if results:
            asked = [np.asarray(q.x) for q in results[-1].queries]
    return np.array(asked, dtype=float).reshape(-1, 7)


def render_queries(learners: dict, out: Path) -> list[Path]:
    """Render the initial demonstration starts and the first learner's queries (like the paper's Fig. 6).

    Args:
        learners: ``(strategy, seed) → learner`` with ``.world`` (a
            :class:`PandaWorld`), ``.demonstrations`` and ``.demonstrated_from``.
        out: output folder.

    Returns:
        The written PNGs: ``panda_initial_starts.png`` and, when the first
        learner requested any configuration, ``panda_queries.png``.
    """
    from .scene import render_configurations

    if not learners:
        return []
    out = Path(out)
    learner = next(iter(learners.values()))
    world = learner.world
    model = scene_for(world.task)
    n_init = len(world.initial_starts())
    initial = np.array([d.start for d in learner.demonstrations[:n_init]])
    paths = [render_configurations(model, initial, out / "panda_initial_starts.png")]
    asked = _requested(learner)
    if len(asked):
        paths.append(render_configurations(model, asked, out / "panda_queries.png"))
    return paths


def query_figure(learner: Any, queries, path: Path) -> Path:
    """The teacher's picture: a MuJoCo render of the requested arm configurations (``queries``: ``(k, 7)``)."""
    from .scene import render_configurations

    return render_configurations(scene_for(learner.world.task), np.asarray(queries, dtype=float).reshape(-1, 7), path)

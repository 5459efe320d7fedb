"""The Panda's query problem: information density, joint-limit barriers, upright prior, collisions."""

from __future__ import annotations

import numpy as np

from planner.constraints.expression import ExpressionConstraint
from planner.constraints.numeric import NumericConstraint
from planner.defaults import BETA
from planner.problems import Problem
from planner.terms.information_density import InformationDensity
from planner.terms.joint_limits import JointLimits
from planner.terms.mapped import MappedTerm
from planner.terms.region_prior import RegionPrior
from planner.terms.upright import UprightPrior

from .kinematics import symbolic_fk, tilt_versine
from .model import HAND_FRAME

__all__ = ["DEFAULTS", "panda_problem"]

#: BGMM components, q components, draws per q component, q-fit iteration cap,
#: extra uniform IPOPT starts, and options of the multi-start IPOPT
#: (:class:`~planner.multistart.MultiStartSolver`, stopped at 100 iterations and tolerance 1e-6);
#: turned into :class:`~planner.query.QueryPlanner` arguments by :func:`planner.problems.planner_kwargs`.
#: ``n_components``: the task-space BGMM's truncation, generous under its Dirichlet-process prior.
#: The loop's settings of this kind: its default strategy (``visits``), the monitor's fixed starts and the
#: rollout strategies' candidates per round (each region-of-interest start costs an IK solve).
#: ``tracker_anchor``: the calibrated tracker's fit (:class:`models.poe.CalibratedTracker`): ``"floor"``, its
#: variance at the goal the floor, so the product's fixed point stays at the target as the data grows.
#: ``tracker_axes``: ``"per-axis"``, one calibrated variance per axis of the cup twist (m/s and rad/s); a
#: joint-space policy (joint velocities, one unit) keeps ``"isotropic"``.
#: ``stabilizer``: ``"calibrated"``, the tracker ``auto`` chooses in task space, without ``auto``'s second set
#: of rollouts per refit; the joint space keeps ``auto``.
#: ``fit_seeds``: 3 BGMM initialisations per task-space refit, the one the monitor predicts best kept
#: (:func:`planner.refit.refit`: on ``panda_wide`` the single fit's held-out success swings with its seed by
#: more than a demonstration's worth, and the monitor follows those swings); the joint space keeps 1.
#: ``fit_warm``: each task-space refit also fits one candidate warm-started from the last kept fit
#: (:func:`planner.refit.refit`: on ``panda_wide`` a refit then undoes less of what was learned, and the
#: curves are ahead of the fresh fits alone); the joint space keeps it off.
#: ``JOINT_COMPONENTS``: the joint-space policy's truncation.
#: The measurements behind each value: docs/benchmarks.md.
JOINT_COMPONENTS = 20
DEFAULTS = {"n_components": 40, "q_components": 10, "n_draws": 8, "qfit_max_iter": 30, "extra_starts": 0,
            "solver_options": {"tol": 1e-6, "max_iter": 100},
            "strategy": "visits", "monitor_starts": 40, "n_candidates": 40, "tracker_anchor": "floor",
            "tracker_axes": "per-axis", "stabilizer": "calibrated", "fit_seeds": 3, "fit_warm": True}


def panda_problem(task, policy, beta: float = BETA, limit_sigma: float = 0.05, upright_sigma: float | None = None,
                  *, world) -> Problem:
    """``H2(p_ep(u|x)) + f_limits(q) + log p_upright(q) [+ β log p_sim]`` (paper §V.B).

    The query variable is the joint configuration ``q`` in both policy spaces.
    In joint space ``x = q``; in task space (``task.policy_space == "task"``)
    the information density is evaluated at the cup pose ``x = φ(q)``
    (:class:`planner.terms.MappedTerm` on the symbolic FK). ``p_sim`` is the
    region of interest's Gaussian mixture at ``φ(q)`` when the task declares one
    (:class:`planner.terms.RegionPrior`), else a Gaussian on the joint ranges.

    Constraints of the NLP: every (body, obstacle) and self-collision pair
    of the FCL world at least ``task.tolerances.collision_margin`` apart (a
    numeric Callback, one row per pair, its curvature neglected), and the cup tilt within
    ``task.tolerances.tilt``. The box bounds are the query region's joint ranges.
    The exact check, independent of the NLP, is the world's
    ``feasibility_margin`` (query region, FCL distances with the margin, tilt).

    Args:
        task: a ``PandaTask``; policy: the fitted ``BGMMPolicy`` (Dx = Du = 7).
        beta: weight of the region prior ``p_sim`` (0: off). It keeps the
            queries where the policy must work, away from the joint extremes
            where the unbounded growth of the epistemic entropy would push them.
        limit_sigma: width of the log-CDF joint-limit barriers (rad).
        upright_sigma: tilt scale of the upright prior (default: half the tolerance).
        world: the :class:`robot.panda.world.PandaWorld` whose FCL world and exact
            ``feasibility_margin`` are used.
    """
    panda, collision = world.panda, world.collision
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)

    def versine(q):
        return tilt_versine(fk(q)[1])

    tol = task.tolerances
    sigma = upright_sigma if upright_sigma is not None else 0.5 * tol.tilt
    low, high = np.asarray(task.low, dtype=float), np.asarray(task.high, dtype=float)
    features = world.features.function
    density = InformationDensity(policy, part="epistemic")
    if task.policy_space == "task":
        density = MappedTerm(density, features, name="information_density")
    terms = [
        density,
        JointLimits(panda.lower, panda.upper, sigma=limit_sigma),
        UprightPrior(versine, sigma=sigma),
    ]
    region = task.region_of_interest
    if beta > 0 and region is not None:
        terms.append(MappedTerm(RegionPrior(region.low, region.high, beta=beta), features, name="region_prior"))
    elif beta > 0:
        terms.append(RegionPrior(low, high, beta=beta))
    constraints = [
        # zero_curvature: the distances' second derivatives are neglected, so IPOPT keeps
        # the exact Hessian of the target (the limited-memory Hessian converges far more
        # slowly on FCL's noisy distances).
        NumericConstraint(panda.nq, collision.n_pairs, tol.collision_margin, np.inf,
                          fun_and_jac=collision.distances_and_jacobian, name="collision", zero_curvature=True),
        ExpressionConstraint(versine, -np.inf, 1.0 - np.cos(tol.tilt), name="tilt"),
    ]

    return Problem(terms, constraints, low, high, world.feasibility_margin)

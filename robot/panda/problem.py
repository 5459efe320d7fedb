"""The Panda's query problem: information density, joint-limit barriers, upright prior, collisions."""

from __future__ import annotations

import numpy as np

from planner.constraints.expression import ExpressionConstraint
from planner.constraints.numeric import NumericConstraint
from planner.problems import Problem
from planner.terms.information_density import InformationDensity
from planner.terms.joint_limits import JointLimits
from planner.terms.mapped import MappedTerm
from planner.terms.region_prior import RegionPrior
from planner.terms.upright import UprightPrior

from .kinematics import symbolic_fk, tilt_versine
from .model import HAND_FRAME

__all__ = ["DEFAULTS", "panda_problem"]

#: ``n_components``: the BGMM's truncation, generous under its Dirichlet-process prior: 40 (20 under-fits
#: once the data grows: held-out success at 26 demonstrations 0.78 / 0.82 with 20, 0.84 / 0.94 with 40,
#: BGMM seeds 0 / 1; at 11 and 16 demonstrations 40 is within noise of 20, README "capacity").
#: BGMM components, q components, draws per q component, q-fit iteration cap,
#: extra uniform IPOPT starts, and options of the multi-start IPOPT
#: (:class:`~planner.multistart.MultiStartSolver`); turned into
#: :class:`~planner.query.QueryPlanner` arguments by :func:`planner.problems.planner_kwargs`.
#: The Panda's runs stop at 100 iterations (converged runs take 25-100; the few
#: that wander to 200 cost a whole core for 1.7 s) and at tolerance 1e-6.
#: Measured trade-offs in README.md.
#: The loop's settings of this kind: its default strategy (``visits``: over 15 rounds, 5 paired seeds; with the
#: isotropic tracker and the kinematic model ahead of random by ≥ 2 SE from round 9 on, 0.95 against 0.85 at 26;
#: with the per-axis tracker and the identified servo gain 0.98 against 0.97, ahead by ≥ 2 SE in 4 of the 15 rounds
#: and behind by ≥ 2 SE in 1 (by 0.016); README "Learning curves with both fixes"), the monitor's fixed starts and the
#: rollout strategies' candidates per round (a region-of-interest start costs ~0.19 s of IK).
#: ``tracker_anchor``: the calibrated tracker's fit (:class:`models.poe.CalibratedTracker`): ``"floor"``, its
#: variance at the goal the floor, so the product's fixed point stays within 1–2 mm of the target as the data
#: grows (the 10 %-anchored fit of session 4 left the rollouts settling 2–5 cm short at 21–26 demonstrations;
#: README "the goal variance").
#: ``tracker_axes``: ``"per-axis"``, one calibrated variance per axis of the cup twist (m/s and rad/s, the
#: isotropic one slowed the product 3-4x on the demonstrated fast yaw: held-out success of the same fitted
#: models, isotropic -> per-axis: 0.90 -> 0.94 at 11 demonstrations, 0.80 / 0.86 / 0.84 -> 0.98 / 0.98 / 0.94 at
#: 26, README "the tracker per axis"); a joint-space policy (joint velocities, one unit) keeps ``"isotropic"``.
#: The joint-space policy's truncation: 20. The capacity study above is of the task space; in joint
#: space 40 components put the planning model's verdict agreement with MuJoCo at 88 % of the 100 pinned
#: starts (20: 92 %; most of the difference a collision predicted where MuJoCo's arm tilts first).
#: ``stabilizer``: ``"calibrated"``. ``auto`` (the tracker the planning model predicts to succeed more often)
#: chose the calibrated tracker in 318 of the 320 task-space rounds with these defaults (all 240 of random,
#: visits and rollout_uncertainty, 78 of 80 of paper; README "Learning curves with both fixes"), and its second
#: 40 rollouts, of the fixed tracker, were the largest part of the refit (~5 s a round); the joint space keeps
#: ``auto`` (the fixed tracker won 16 of its 320 rounds in session 6).
JOINT_COMPONENTS = 20
DEFAULTS = {"n_components": 40, "q_components": 10, "n_draws": 8, "qfit_max_iter": 30, "extra_starts": 0,
            "solver_options": {"tol": 1e-6, "max_iter": 100},
            "strategy": "visits", "monitor_starts": 40, "n_candidates": 40, "tracker_anchor": "floor",
            "tracker_axes": "per-axis", "stabilizer": "calibrated"}


def panda_problem(task, policy, beta: float = 1.0, limit_sigma: float = 0.05, upright_sigma: float | None = None,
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
        # the exact Hessian of the target (measured: converges in 20-70 iterations, where
        # the limited-memory Hessian wanders past 300 on FCL's noisy distances).
        NumericConstraint(panda.nq, collision.n_pairs, tol.collision_margin, np.inf,
                          fun_and_jac=collision.distances_and_jacobian, name="collision", zero_curvature=True),
        ExpressionConstraint(versine, -np.inf, 1.0 - np.cos(tol.tilt), name="tilt"),
    ]

    return Problem(terms, constraints, low, high, world.feasibility_margin)

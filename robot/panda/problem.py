"""The Panda's query problem: information density, joint-limit barriers, upright prior, collisions."""

from __future__ import annotations

import numpy as np

from planner.constraints.expression import ExpressionConstraint
from planner.constraints.numeric import NumericConstraint
from planner.problems import Problem
from planner.terms.information_density import InformationDensity
from planner.terms.joint_limits import JointLimits
from planner.terms.region_prior import RegionPrior
from planner.terms.upright import UprightPrior

from .kinematics import symbolic_fk, tilt_versine
from .model import HAND_FRAME

__all__ = ["DEFAULTS", "panda_problem"]

#: BGMM components, q components, draws per q component, q-fit iteration cap,
#: extra uniform IPOPT starts, and options of the multi-start IPOPT
#: (:class:`~planner.multistart.MultiStartSolver`); turned into
#: :class:`~planner.query.QueryPlanner` arguments by :func:`planner.problems.planner_kwargs`.
#: The Panda's runs stop at 100 iterations (converged runs take 25-100; the few
#: that wander to 200 cost a whole core for 1.7 s) and at tolerance 1e-6.
#: Measured trade-offs in README.md.
DEFAULTS = {"n_components": 20, "q_components": 10, "n_draws": 8, "qfit_max_iter": 30, "extra_starts": 0,
            "solver_options": {"tol": 1e-6, "max_iter": 100}}


def panda_problem(task, policy, beta: float = 1.0, limit_sigma: float = 0.05, upright_sigma: float | None = None,
                  *, world) -> Problem:
    """``H2(p_ep(q̇|q)) + f_limits(q) + log p_upright(q) [+ β log p_sim(q)]`` (paper §V.B).

    Constraints of the NLP: every (body, obstacle) and self-collision pair
    of the FCL world at least ``task.tolerances.collision_margin`` apart (a
    numeric Callback, one row per pair, its curvature neglected), and the cup tilt within
    ``task.tolerances.tilt``. The box bounds are the query region's joint ranges.
    The exact check, independent of the NLP, is the world's
    ``feasibility_margin`` (query region, FCL distances with the margin, tilt).

    Args:
        task: a ``PandaTask``; policy: the fitted ``BGMMPolicy`` (Dx = Du = 7).
        beta: weight of the Gaussian region prior ``p_sim`` on the joint ranges
            (0: off). It keeps the queries away from the joint extremes, where
            the unbounded growth of the epistemic entropy would push them.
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
    terms = [
        InformationDensity(policy, part="epistemic"),
        JointLimits(panda.lower, panda.upper, sigma=limit_sigma),
        UprightPrior(versine, sigma=sigma),
    ]
    if beta > 0:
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

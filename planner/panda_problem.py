"""The Panda's query problem: information density, joint-limit barriers, upright prior, collisions."""

from __future__ import annotations

import numpy as np

from .constraints.expression import ExpressionConstraint
from .constraints.numeric import NumericConstraint
from .problems import Problem
from .terms.information_density import InformationDensity
from .terms.joint_limits import JointLimits
from .terms.region_prior import RegionPrior
from .terms.upright import UprightPrior

__all__ = ["panda_problem"]


def panda_problem(task, policy, beta: float = 0.0, limit_sigma: float = 0.05, upright_sigma: float | None = None,
                  collision=None) -> Problem:
    """``H2(p_ep(q̇|q)) + f_limits(q) + log p_upright(q) [+ β log p_sim(q)]`` (paper §V.B).

    Constraints of the NLP: every (body, obstacle) and self-collision pair
    of the FCL world at least ``task.tolerances.collision_margin`` apart (a
    numeric Callback, one row per pair), and the cup tilt within
    ``task.tolerances.tilt``. The box bounds are the query region's joint ranges.
    The exact check, independent of the NLP, is the task's own
    (limits, tilt, FCL distances with the margin).

    Args:
        task: a ``PandaTask``; policy: the fitted ``BGMMPolicy`` (Dx = Du = 7).
        beta: weight of the Gaussian region prior on the joint ranges (0: off; the
            paper uses the joint-limit barriers instead).
        limit_sigma: width of the log-CDF joint-limit barriers (rad).
        upright_sigma: tilt scale of the upright prior (default: half the tolerance).
        collision: a ``robot.panda.collision.CollisionWorld`` (built when ``None``).
    """
    from robot.panda.collision import CollisionWorld
    from robot.panda.kinematics import symbolic_fk, tilt, tilt_versine
    from robot.panda.model import HAND_FRAME, load_panda

    panda = load_panda()
    world = collision if collision is not None else CollisionWorld(panda, task)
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
        NumericConstraint(panda.nq, world.n_pairs, tol.collision_margin, np.inf,
                          fun_and_jac=world.distances_and_jacobian, name="collision"),
        ExpressionConstraint(versine, -np.inf, 1.0 - np.cos(tol.tilt), name="tilt"),
    ]

    def feasibility(q: np.ndarray) -> float:
        q = np.asarray(q, dtype=float)
        limits = float(min(np.min(q - panda.lower), np.min(panda.upper - q)))
        clearance = float(world.min_distance(q)) - tol.collision_margin
        upright = tol.tilt - float(tilt(task.cup_pose(q)[1]))
        return min(limits, clearance, upright)

    return Problem(terms, constraints, low, high, feasibility)

"""One phase of the q fit: IPOPT with the exact Hessian, or scipy's L-BFGS-B on the objective and its gradient."""

from __future__ import annotations

import math
from typing import Callable

import casadi as ca
import numpy as np
from scipy.optimize import Bounds, minimize

from models.errors import SolverError

__all__ = ["ACCEPTABLE_STATUSES", "ipopt_phase", "lbfgsb_phase"]

#: IPOPT return statuses after which the iterate is kept (and the status recorded).
ACCEPTABLE_STATUSES: frozenset[str] = frozenset(
    {
        "Solve_Succeeded",
        "Solved_To_Acceptable_Level",
        "Maximum_Iterations_Exceeded",
        "Search_Direction_Becomes_Too_Small",
    }
)


def ipopt_phase(
    solver: ca.Function, w0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, phase: str
) -> tuple[np.ndarray, int, str]:
    """IPOPT from ``w0`` within ``[lbx, ubx]``; returns ``(w, iterations, status)``.

    The NLP has no parameters (the q fit's callbacks read the target's from
    :class:`~planner.nlp_callbacks.Parameters`).

    Raises:
        SolverError: the status is not one of :data:`ACCEPTABLE_STATUSES`.
    """
    sol = solver(x0=w0, lbx=lbx, ubx=ubx)
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    iters = int(stats.get("iter_count", 0))
    if status not in ACCEPTABLE_STATUSES:
        raise SolverError(
            f"IPOPT failed in the {phase}-weights phase "
            f"with status '{status}' after {iters} iterations"
        )
    return np.asarray(sol["x"]).reshape(-1), iters, status


def lbfgsb_phase(
    fg: Callable[[np.ndarray, np.ndarray], tuple[float, np.ndarray]], w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, phase: str,
    max_iter: int, tol: float,
) -> tuple[np.ndarray, int, str]:
    """scipy L-BFGS-B from ``w0`` within ``[lbx, ubx]``; returns ``(w, iterations, status)``.

    ``fg(w, p) -> (objective, gradient)`` (numpy). Every termination (converged,
    iteration limit, a line search that cannot progress) is accepted — the
    caller keeps the better of start and end; a non-finite objective or
    gradient raises :class:`SolverError`.
    """

    def fun_and_grad(w: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = fg(w, p)
        f, g = float(f), np.asarray(g, dtype=float).ravel()
        if not (math.isfinite(f) and np.all(np.isfinite(g))):
            raise SolverError(
                f"L-BFGS-B, {phase}-weights phase: the objective or its gradient is not finite "
                f"at an iterate (value {f})"
            )
        return f, g

    res = minimize(
        fun_and_grad, w0, jac=True, method="L-BFGS-B", bounds=Bounds(lbx, ubx),
        options={"maxiter": max_iter, "maxcor": 20, "gtol": tol, "ftol": 1e-12},
    )
    return np.asarray(res.x, dtype=float), int(res.nit), f"L-BFGS-B: {res.message}"

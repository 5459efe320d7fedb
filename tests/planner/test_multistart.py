"""The multi-start IPOPT solver: forked starts equal sequential ones, the repair of violated starts, failures named."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from models.errors import InvalidInputError, SolverError
from planner.constraints import BoxClearance, NumericConstraint
from planner.multistart import MultiStartSolver
from planner.target import Target
from planner.terms import ExpressionTerm

from _references import exact_box_sdf


def test_multistart_in_forked_processes_equals_sequential():
    """n_jobs > 1 forks workers; with a numeric Callback constraint the runs are the same, in order."""
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x - ca.DM([0.1, 0.2])) + 0.3 * ca.sin(4 * x[0]))], dim=2)
    numeric = NumericConstraint(2, 1, 0.5, np.inf, fun=lambda x: [x @ x], jac=lambda x: [2 * x])
    solver = MultiStartSolver(target, [numeric], [-2, -2], [2, 2])
    starts = np.random.default_rng(0).uniform(-2, 2, (5, 2))
    seq = solver.solve(starts, n_jobs=1)
    par = solver.solve(starts, n_jobs=2)
    assert [r.status for r in seq] == [r.status for r in par]
    for a, b in zip(seq, par):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.start, b.start)
    with pytest.raises(InvalidInputError, match="n_jobs"):
        solver.solve(starts, n_jobs=0)


def test_repair_moves_a_start_out_of_violated_constraints_and_ipopt_converges():
    """Starts inside an obstacle are projected out (Gauss-Newton on the violated rows) before IPOPT."""
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x - ca.DM([0.05, 0.0])))], dim=2)
    box = BoxClearance([[0.0, 0.0]], [[0.3, 0.2]], margin=0.05)
    solver = MultiStartSolver(target, [box], [-1, -1], [1, 1])
    inside = np.array([0.1, 0.05])
    x, steps = solver.repair(inside)
    assert steps >= 1 and solver.constraint_margin(x) >= 0
    assert exact_box_sdf(x[None], np.zeros(2), np.array([0.3, 0.2]))[0] >= 0.05
    run = solver.solve([inside])[0]
    assert run.converged and run.repair_steps == steps
    np.testing.assert_array_equal(run.seed, inside)
    np.testing.assert_allclose(run.start, x)
    # a feasible start is left alone
    y, k = solver.repair([0.8, 0.8])
    assert k == 0 and np.array_equal(y, [0.8, 0.8])
    no_repair = MultiStartSolver(target, [box], [-1, -1], [1, 1], repair_steps=0).solve([inside])[0]
    np.testing.assert_array_equal(no_repair.start, inside)


def test_a_worker_that_dies_gives_a_solver_error():
    """A crash inside a forked IPOPT worker (here: the constraint kills its process) is named, not hung on."""
    import os

    def fun(x):
        if os.getpid() != parent:
            os._exit(3)
        return [x @ x]

    parent = os.getpid()
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x))], dim=2)
    numeric = NumericConstraint(2, 1, 0.5, np.inf, fun=fun, jac=lambda x: [2 * x])
    solver = MultiStartSolver(target, [numeric], [-2, -2], [2, 2], repair_steps=0)
    with pytest.raises(SolverError, match="worker process died"):
        solver.solve(np.array([[1.0, 1.0], [-1.0, 1.0]]), n_jobs=2)


def test_bad_parallel_and_repair_options_are_named():
    from planner.query import QueryPlanner

    target_terms = [ExpressionTerm(lambda x: -ca.sumsqr(x))]
    with pytest.raises(InvalidInputError, match="n_jobs"):
        QueryPlanner(target_terms, [], [-1, -1], [1, 1], n_components=1, n_draws=3, n_jobs=0)
    with pytest.raises(InvalidInputError, match="repair_steps"):
        MultiStartSolver(Target(target_terms, dim=2), [], [-1, -1], [1, 1], repair_steps=-1)
    with pytest.raises(InvalidInputError, match="repair_steps"):
        MultiStartSolver(Target(target_terms, dim=2), [], [-1, -1], [1, 1], repair_steps=2.5)

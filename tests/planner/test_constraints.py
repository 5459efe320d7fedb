"""Constraints of the query NLP: the smooth box distance against the exact one, numeric constraints in IPOPT."""

from __future__ import annotations

import casadi as ca
import numpy as np

from planner.constraints import BoxClearance, ExpressionConstraint, NumericConstraint
from planner.multistart import MultiStartSolver
from planner.target import Target
from planner.terms import ExpressionTerm

from _references import exact_box_sdf


def _smooth_box_by_hand(X, c, h, tau):
    """The docstring's formula of ``smooth_box_distance`` in numpy (scipy's logsumexp)."""
    from scipy.special import logsumexp

    def softplus(z):
        return tau * np.logaddexp(0.0, z / tau)

    q = np.sqrt((X - c) ** 2 + tau**2) - h
    outside = np.sqrt(np.sum(softplus(q) ** 2, axis=1) + tau**2)
    return outside - softplus(-tau * logsumexp(q / tau, axis=1))


def test_smooth_box_distance_is_its_documented_formula():
    """Within the bias band other smooth distances would do too; this pins the documented one."""
    tau = 1e-3
    c, h = np.array([0.2, -0.1]), np.array([0.3, 0.15])
    con = BoxClearance([c], [h], tau=tau)
    x = ca.MX.sym("x", 2)
    f = ca.Function("d", [x], [con.rows(x).g])
    rng = np.random.default_rng(3)
    X = np.vstack([rng.uniform(-1, 1, (2000, 2)), c + h * rng.choice([-1, 1], (500, 2)) + 5 * tau * rng.normal(size=(500, 2))])
    smooth = np.asarray(f.map(len(X))(X.T)).ravel()
    # measured: 2.2e-16 at most (round-off); bound 1e-12
    np.testing.assert_allclose(smooth, _smooth_box_by_hand(X, c, h, tau), rtol=0, atol=1e-12)


def test_smooth_box_distance_and_the_nlp_bound_against_the_exact_distance():
    """The smooth distance vs the exact one (written here) on a dense grid.

    Measured with τ = 1e-3: the smooth distance never under-estimates the exact one
    and over-estimates it by at most 2.314 τ, on the box's medial line where its
    centre line crosses it (τ from ``|z|_τ``, τ from the outer root, 0.31 τ from the
    smooth max; the grid, step 0.01, contains that point). The NLP's bound must cover
    the over-estimate (feasible points keep the exact margin) without being
    over-conservative: its offset above the margin (``BoxClearance.bias``: 5.09 τ,
    2.2 x the measured over-estimate) must lie in [1, 3] x it. Read off the NLP rows.
    """
    tau, margin = 1e-3, 0.05
    c, h = np.array([0.2, -0.1]), np.array([0.3, 0.15])
    con = BoxClearance([c], [h], margin=margin, tau=tau)
    x = ca.MX.sym("x", 2)
    rows = con.rows(x)
    f = ca.Function("d", [x], [rows.g])
    xs = np.linspace(-1, 1, 201)
    X = np.array(np.meshgrid(xs, xs)).reshape(2, -1).T
    err = np.asarray(f.map(len(X))(X.T)).ravel() - exact_box_sdf(X, c, h)
    over = err.max()
    assert 2.30 * tau <= over <= 2.33 * tau
    assert err.min() >= -1e-12
    offset = rows.lb[0] - margin
    assert over <= offset <= 3 * over
    assert np.isinf(rows.ub[0])


def test_numeric_constraint_in_ipopt_matches_expression_constraint():
    """A user numeric constraint with its Jacobian gives the same optimum as the CasADi expression."""
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x - ca.DM([0.1, 0.2])))], dim=2)
    numeric = NumericConstraint(2, 1, 0.5, np.inf, fun=lambda x: [x @ x], jac=lambda x: [2 * x])
    symbolic = ExpressionConstraint(lambda x: ca.sumsqr(x), 0.5, np.inf)
    a = MultiStartSolver(target, [numeric], [-2, -2], [2, 2]).solve([[1.0, 1.0]])[0]
    b = MultiStartSolver(target, [symbolic], [-2, -2], [2, 2]).solve([[1.0, 1.0]])[0]
    assert a.converged and b.converged
    np.testing.assert_allclose(a.x, b.x, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(a.x), np.sqrt(0.5), atol=1e-6)
    # the analytic optimum: the projection of (0.1, 0.2) onto the circle of radius sqrt(0.5)
    np.testing.assert_allclose(a.x, np.sqrt(0.5) * np.array([0.1, 0.2]) / np.hypot(0.1, 0.2), atol=1e-5)

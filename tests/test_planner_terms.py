"""Terms and constraints of the query NLP against their numpy twins and finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from models import BGMMPolicy, renyi2
from models.errors import InvalidInputError, NotFittedError, SolverError
from planner.constraints import BoxClearance, ExpressionConstraint, NumericConstraint
from planner.multistart import MultiStartSolver
from planner.target import Target
from planner.terms import ExpressionTerm, InformationDensity, RegionPrior

from _finite_differences import second_differences


@pytest.fixture(scope="module")
def policy_xu():
    """A policy with Dx = 2, Du = 2 (the 2D task's shape) on data from two strands."""
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1, 300)
    X = np.column_stack([t - 0.5, 0.3 * np.sin(3 * t)]) + 0.02 * rng.standard_normal((300, 2))
    U = np.column_stack([np.ones_like(t), np.cos(3 * t)]) + 0.05 * rng.standard_normal((300, 2))
    return BGMMPolicy(8, random_state=0).fit(X, U)


@pytest.mark.parametrize("part", ["epistemic", "aleatoric", "total"])
def test_information_density_equals_numpy_renyi2(policy_xu, part):
    target = Target([InformationDensity(policy_xu, part=part)], dim=2)
    X = np.random.default_rng(0).uniform(-2, 2, (200, 2))
    numpy_h2 = renyi2(policy_xu.condition(X).moment_matched(part))
    np.testing.assert_allclose(target.evaluate(X), numpy_h2, rtol=0, atol=1e-10)


def test_information_density_padded_after_refit_with_fewer_components(policy_xu):
    """The term is built for n_components; a refit that keeps fewer is padded with zero weight."""
    policy = BGMMPolicy(8, random_state=0).fit(policy_xu.bgmm_.means_[:, :2].repeat(3, 0) + 0.01 * np.arange(24)[:, None],
                                               np.ones((24, 2)) + 0.01 * np.arange(48).reshape(24, 2))
    term = InformationDensity(policy)
    target = Target([term], dim=2)
    X = np.random.default_rng(3).uniform(-1, 1, (50, 2))
    before = target.evaluate(X)
    rng = np.random.default_rng(4)
    policy.fit(rng.uniform(-1, 1, (30, 2)), rng.normal(size=(30, 2)))
    assert policy.predictive_.n_components <= 8
    after = target.evaluate(X)
    np.testing.assert_allclose(after, renyi2(policy.condition(X).moment_matched("epistemic")), atol=1e-10)
    assert not np.allclose(before, after)


def test_information_density_gradient_matches_finite_differences(policy_xu):
    target = Target([InformationDensity(policy_xu), RegionPrior([-1, -1], [1, 1], beta=0.5)], dim=2)
    X = np.random.default_rng(5).uniform(-1.5, 1.5, (20, 2))
    grad = target.gradient(X)
    h = 1e-6
    fd = np.column_stack([(target.evaluate(X + h * e) - target.evaluate(X - h * e)) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


def test_epistemic_information_density_grows_away_from_data(policy_xu):
    target = Target([InformationDensity(policy_xu)], dim=2)
    direction = np.array([0.6, 0.8])
    radii = np.linspace(2, 20, 10)
    vals = target.evaluate(radii[:, None] * direction)
    assert np.all(np.diff(vals) > 0)


def test_information_density_needs_fitted_policy():
    with pytest.raises(NotFittedError, match="fitted"):
        InformationDensity(BGMMPolicy(3))
    with pytest.raises(InvalidInputError, match="part"):
        InformationDensity(BGMMPolicy(3), part="nope", n_states=2, n_actions=2)


def test_region_prior_is_gaussian_with_uniform_moments():
    low, high = np.array([-1.0, 0.0]), np.array([3.0, 0.5])
    term = RegionPrior(low, high, beta=2.0)
    target = Target([term], dim=2)
    X = np.random.default_rng(0).uniform(-3, 3, (30, 2))
    # The uniform on [a, b] has mean (a+b)/2 and variance (b-a)²/12: check those by Monte Carlo too.
    u = np.random.default_rng(1).uniform(low, high, (200_000, 2))
    np.testing.assert_allclose(term.mean, u.mean(0), atol=5e-3)
    np.testing.assert_allclose(term.var, u.var(0), rtol=1e-2)
    ref = 2.0 * multivariate_normal(term.mean, np.diag(term.var)).logpdf(X)
    np.testing.assert_allclose(target.evaluate(X), ref, atol=1e-10)


def test_region_prior_rejects_bad_bounds():
    with pytest.raises(InvalidInputError, match="high > low"):
        RegionPrior([0, 0], [1, 0])
    with pytest.raises(InvalidInputError, match="beta"):
        RegionPrior([0, 0], [1, 1], beta=-1)


def test_expression_term_and_breakdown():
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x - 1), name="bowl"), RegionPrior([0, 0], [2, 2])], dim=2)
    X = np.array([[1.0, 1.0], [0.0, 2.0]])
    parts = target.evaluate_terms(X)
    np.testing.assert_allclose(parts["bowl"], [0.0, -2.0])
    np.testing.assert_allclose(parts["bowl"] + parts["region_prior"], target.evaluate(X))


def _exact_box_sdf(X, c, h):
    q = np.abs(X - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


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
    err = np.asarray(f.map(len(X))(X.T)).ravel() - _exact_box_sdf(X, c, h)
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


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_function_equals_the_point_function(policy_xu, threads):
    """The vectorised MX batch (information density and a mapped term) against the SX point function."""
    target = Target([InformationDensity(policy_xu), RegionPrior([-1, -1], [1, 1], beta=0.5)], dim=2)
    X = np.random.default_rng(7).uniform(-2, 2, (24, 2))
    batch = target.batch_function(24, threads=threads)
    p = target.parameters()
    np.testing.assert_allclose(np.asarray(batch(X.T, p)).ravel(), target.evaluate(X, p), rtol=0, atol=1e-12)
    Xs = ca.MX.sym("X", 2, 24)
    grad = ca.Function("g", [Xs], [ca.gradient(ca.sum2(batch(Xs, p)), Xs)])
    np.testing.assert_allclose(np.asarray(grad(X.T)).T, target.gradient(X, p), rtol=0, atol=1e-10)


def test_information_density_is_stable_far_from_the_data(policy_xu):
    """The column-wise log-sum-exp shifts: finite values and gradients at 1e3 from the data."""
    target = Target([InformationDensity(policy_xu)], dim=2)
    X = np.array([[1e3, -1e3], [0.0, 5e2], [-7e2, 1.0]])
    vals = np.asarray(target.batch_function(3)(X.T, target.parameters())).ravel()
    assert np.all(np.isfinite(vals)) and np.all(np.isfinite(target.gradient(X)))
    np.testing.assert_allclose(vals, renyi2(policy_xu.condition(X).moment_matched("epistemic")), rtol=1e-12)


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
    assert _exact_box_sdf(x[None], np.zeros(2), np.array([0.3, 0.2]))[0] >= 0.05
    run = solver.solve([inside])[0]
    assert run.converged and run.repair_steps == steps
    np.testing.assert_array_equal(run.seed, inside)
    np.testing.assert_allclose(run.start, x)
    # a feasible start is left alone
    y, k = solver.repair([0.8, 0.8])
    assert k == 0 and np.array_equal(y, [0.8, 0.8])
    no_repair = MultiStartSolver(target, [box], [-1, -1], [1, 1], repair_steps=0).solve([inside])[0]
    np.testing.assert_array_equal(no_repair.start, inside)


def test_information_density_with_many_actions_equals_numpy_renyi2():
    """Du = 11 > 8: the log-determinant's products are taken in chunks of 8 factors."""
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (300, 2))
    U = np.column_stack([np.sin(k * X[:, 0]) + np.cos(X[:, 1]) for k in range(11)]) + 0.05 * rng.normal(size=(300, 11))
    policy = BGMMPolicy(4, random_state=0).fit(X, U)
    target = Target([InformationDensity(policy)], dim=2)
    Q = rng.uniform(-2, 2, (40, 2))
    np.testing.assert_allclose(target.evaluate(Q), renyi2(policy.condition(Q).moment_matched("epistemic")), atol=1e-10)
    np.testing.assert_allclose(np.asarray(target.batch_function(40)(Q.T, target.parameters())).ravel(),
                               target.evaluate(Q), atol=1e-12)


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


def test_region_prior_of_a_union_is_the_volume_weighted_gaussian_mixture():
    """RegionPrior on several boxes against scipy's normal densities, mixed by volume by hand."""
    low = np.array([[0.0, 0.0], [2.0, -1.0]])
    high = np.array([[1.0, 2.0], [5.0, 0.0]])
    prior = RegionPrior(low, high, beta=0.7)
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 6, (50, 2))
    vol = np.prod(high - low, axis=1)
    ref = np.log(sum(v / vol.sum() * multivariate_normal(0.5 * (lo + hi), np.diag((hi - lo) ** 2 / 12)).pdf(X)
                     for v, lo, hi in zip(vol, low, high)))
    assert np.allclose(prior.log_density(X), ref, atol=1e-12)
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [prior.expression(x, ca.SX.sym("p", 0))])
    assert np.allclose([float(f(xi)) for xi in X], 0.7 * ref, atol=1e-10)


def test_region_prior_of_one_box_is_unchanged():
    prior = RegionPrior([-1.0, -2.0], [1.0, 2.0], beta=2.0)
    x = np.array([0.3, -1.1])
    var = np.array([4.0, 16.0]) / 12.0
    expected = 2.0 * (-0.5 * np.sum(x ** 2 / var) - 0.5 * np.sum(np.log(2 * np.pi * var)))
    xs = ca.SX.sym("x", 2)
    assert float(ca.Function("f", [xs], [prior.expression(xs, ca.SX.sym("p", 0))])(x)) == pytest.approx(expected, abs=1e-12)


def test_mapped_term_is_the_term_at_the_features_with_chain_rule_gradients():
    """t(φ(x)) against the term evaluated at φ(x) by hand, and its gradient against central differences."""
    from planner.terms import MappedTerm

    xs = ca.SX.sym("x", 3)
    phi = ca.Function("phi", [xs], [ca.vertcat(ca.sin(xs[0]) + xs[1] ** 2, xs[2] * xs[0])])
    inner = RegionPrior([-1.0, -1.0], [1.0, 2.0], beta=1.0)
    term = MappedTerm(inner, phi)
    p = ca.SX.sym("p", 0)
    f = ca.Function("f", [xs], [term.expression(xs, p)])
    g = ca.Function("g", [xs], [ca.gradient(term.expression(xs, p), xs)])
    rng = np.random.default_rng(1)
    for x in rng.normal(size=(5, 3)):
        y = np.array([np.sin(x[0]) + x[1] ** 2, x[2] * x[0]])
        assert float(f(x)) == pytest.approx(float(inner.log_density(y[None])[0]), abs=1e-12)
        h = 1e-6
        fd = [(float(f(x + h * e)) - float(f(x - h * e))) / (2 * h) for e in np.eye(3)]
        assert np.allclose(np.array(g(x)).ravel(), fd, atol=1e-7)
    X = ca.MX.sym("X", 3, 4)
    batch = ca.Function("b", [X], [term.batch_expression(X, ca.MX.sym("p", 0))])
    pts = rng.normal(size=(3, 4))
    assert np.allclose(np.array(batch(pts)).ravel(), [float(f(c)) for c in pts.T], atol=1e-12)


def test_query_hess_lag_equals_second_differences_of_the_values(policy_xu):
    """IPOPT's ``hess_lag`` of the query NLP against finite differences of values checked elsewhere.

    ``lam_f·(-log p̃) + lam_gᵀ g``: the objective's values are the target's (equal to numpy's
    ``renyi2`` above), the constraints' the smooth box distance (against the exact one above)
    and a cubic. Measured: relative error 6.7e-7 (h = 1e-4, second differences); bound 3e-6
    (factor 4.5).
    A flipped sign, a dropped ``lam_f`` or a missing constraint part is off by O(1).
    """
    target = Target([InformationDensity(policy_xu), RegionPrior([-1, -1], [1, 1], beta=0.5)], dim=2)
    box = BoxClearance([[0.3, 0.2]], [[0.2, 0.1]], margin=0.05, tau=1e-2)
    circle = ExpressionConstraint(lambda x: ca.sumsqr(x) + 0.5 * x[0] * x[1] ** 2, 0.1, np.inf)
    solver = MultiStartSolver(target, [box, circle], [-2, -2], [2, 2])
    assert solver.hessian == "exact"
    hess_lag = solver._solver.get_function("nlp_hess_l")
    p = target.parameters()
    rng = np.random.default_rng(8)
    worst = 0.0
    for x0 in rng.uniform(-1.2, 1.2, (4, 2)):
        lam_f, lam_g = rng.uniform(0.5, 2.0), rng.normal(size=2)

        def lagrangian(x):
            g = np.asarray(solver._g(x)).ravel()
            return -lam_f * target.evaluate(x[None])[0] + lam_g @ g

        ours = np.asarray(ca.densify(hess_lag(x0, p, lam_f, lam_g)))
        ours = np.triu(ours) + np.triu(ours, 1).T
        ref = second_differences(lagrangian, x0, 1e-4)
        worst = max(worst, np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))
    assert worst <= 3e-6, worst


def test_bounds_of_another_dimension_than_the_policy_are_refused():
    from planner import QueryPlanner

    rng = np.random.default_rng(0)
    policy = BGMMPolicy(3, random_state=0).fit(rng.normal(size=(80, 2)), rng.normal(size=(80, 2)))
    with pytest.raises(InvalidInputError, match="'information_density' is defined on 2-dimensional points, but the query has 3"):
        QueryPlanner([InformationDensity(policy)], [], [-1, -1, -1], [1, 1, 1])
    with pytest.raises(InvalidInputError, match="'region_prior' is defined on 2-dimensional points"):
        Target([RegionPrior([-1, -1], [1, 1])], dim=3)


def _casadi_value_and_gradient(term, X):
    """The term's CasADi batch expression and CasADi's reverse-mode gradient (the path the closed form replaced)."""
    Xs, ps = ca.MX.sym("X", *X.shape), ca.MX.sym("p", term.n_params)
    row = term.batch_expression(Xs, ps)
    value, grad = ca.Function("ref", [Xs, ps], [row, ca.gradient(ca.sum2(row), Xs)])(X, term.parameters())
    return np.asarray(value).ravel(), np.asarray(grad)


@pytest.mark.parametrize("part", ["epistemic", "aleatoric", "total"])
def test_information_density_closed_form_gradient_equals_casadi_and_finite_differences(policy_xu, part):
    """``InformationDensity.value_and_gradient`` (numpy, reverse mode by hand) against CasADi's AD of
    ``batch_expression`` to 1e-10 (measured: 2e-15 values, 2e-13 gradients), and against central
    differences of the numpy ``renyi2`` (measured 1e-8; bound 1e-6)."""
    term = InformationDensity(policy_xu, part=part)
    X = np.random.default_rng(11).uniform(-2, 2, (2, 40))
    value, grad = term.value_and_gradient(X, term.parameters())
    ref_value, ref_grad = _casadi_value_and_gradient(term, X)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10 * max(1.0, np.abs(ref_grad).max()))
    np.testing.assert_allclose(value, renyi2(policy_xu.condition(X.T).moment_matched(part)), atol=1e-10)
    h = 1e-6
    fd = np.stack([(renyi2(policy_xu.condition((X + h * e[:, None]).T).moment_matched(part))
                    - renyi2(policy_xu.condition((X - h * e[:, None]).T).moment_matched(part))) / (2 * h)
                   for e in np.eye(2)])
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6)


@pytest.fixture
def many_actions():
    """``(term, rng)``: the information density of a Dx = 3, Du = 9 policy with fewer components than the
    term's, and the generator that drew its data (the tests draw their query points from it next)."""
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (200, 3))
    U = np.column_stack([np.sin((i + 1) * X[:, i % 3]) for i in range(9)]) + 0.05 * rng.normal(size=(200, 9))
    return InformationDensity(BGMMPolicy(6, random_state=0).fit(X, U)), rng


def test_information_density_closed_form_with_many_actions_and_padding(many_actions):
    """Du = 9 (two product blocks in the log-determinant) and a policy with fewer components than the term's."""
    term, rng = many_actions
    Xq = rng.uniform(-1.5, 1.5, (3, 25))
    value, grad = term.value_and_gradient(Xq, term.parameters())
    ref_value, ref_grad = _casadi_value_and_gradient(term, Xq)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10 * max(1.0, np.abs(ref_grad).max()))


def _casadi_hessians(term, X):
    """CasADi's Hessian of the term's batch expression at each column (the reference for the closed forms)."""
    d = X.shape[0]
    xs, ps = ca.SX.sym("x", d), ca.SX.sym("p", term.n_params)
    hess = ca.Function("ref_h", [xs, ps], [ca.hessian(term.batch_expression(xs, ps), xs)[0]])
    return np.stack([np.asarray(hess(X[:, i], term.parameters())) for i in range(X.shape[1])], axis=-1)


@pytest.mark.parametrize("part", ["epistemic", "aleatoric", "total"])
def test_information_density_complex_step_hessian_equals_casadi(policy_xu, part):
    """``value_gradient_hessian`` (complex step on the hand-written reverse mode, active components only)
    against CasADi's Hessian of ``batch_expression`` over all padded components, to 1e-10 (measured 1e-15
    relative), and against central differences of the closed-form gradient (bound 1e-6)."""
    term = InformationDensity(policy_xu, part=part)
    assert policy_xu.conditioner_.m_in.shape[0] < term.n_max  # some components are padding
    X = np.random.default_rng(12).uniform(-2, 2, (2, 30))
    value, grad, hess = term.value_gradient_hessian(X, term.parameters())
    ref_value, ref_grad = _casadi_value_and_gradient(term, X)
    ref_hess = _casadi_hessians(term, X)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10 * max(1.0, np.abs(ref_grad).max()))
    np.testing.assert_allclose(hess, ref_hess, rtol=0, atol=1e-10 * max(1.0, np.abs(ref_hess).max()))
    h = 1e-6
    fd = np.stack([(term.value_and_gradient(X + h * e[:, None], term.parameters())[1]
                    - term.value_and_gradient(X - h * e[:, None], term.parameters())[1]) / (2 * h)
                   for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(hess, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_information_density_hessian_with_many_actions_and_padding(many_actions):
    """Du = 9, Dx = 3: the complex step through the blocked log-determinant, against CasADi."""
    term, rng = many_actions
    Xq = rng.uniform(-1.5, 1.5, (3, 12))
    _, _, hess = term.value_gradient_hessian(Xq, term.parameters())
    ref = _casadi_hessians(term, Xq)
    np.testing.assert_allclose(hess, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_target_value_gradient_hessian_sums_every_term_kind(policy_xu):
    """Target.value_gradient_hessian: the closed form, the default CasADi one (region prior, an expression
    term) and a mapped term, against CasADi's Hessian of the whole target function."""
    from planner.terms import MappedTerm

    z = ca.SX.sym("z", 2)
    phi = ca.Function("phi", [z], [ca.vertcat(z[0] + 0.3 * ca.sin(z[1]), z[1] - 0.2 * z[0] ** 2)])
    terms = [InformationDensity(policy_xu), MappedTerm(InformationDensity(policy_xu), phi, name="density@phi"),
             RegionPrior([-1, -1], [1, 1]), ExpressionTerm(lambda x: -ca.sumsqr(x) * ca.cos(x[0]), name="wavy")]
    target = Target(terms, dim=2)
    X = np.random.default_rng(4).uniform(-1.5, 1.5, (20, 2))
    p = target.parameters()
    value, grad, hess = target.value_gradient_hessian(X.T, p)
    hfun = ca.Function("h", [target.x_sym, target.p_sym], [ca.hessian(target.expr, target.x_sym)[0]])
    ref = np.stack([np.asarray(hfun(x, p)) for x in X], axis=-1)
    np.testing.assert_allclose(value, target.evaluate(X), rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, target.gradient(X).T, rtol=0, atol=1e-10 * max(1.0, np.abs(grad).max()))
    np.testing.assert_allclose(hess, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))
    # The mapped term's chain rule, by central differences of the summed numpy gradients (bound 1e-6 relative).
    h = 1e-6
    fd = np.stack([(target.value_and_gradient(X.T + h * e[:, None], p)[1]
                    - target.value_and_gradient(X.T - h * e[:, None], p)[1]) / (2 * h) for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(hess, fd, rtol=0, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_target_value_and_gradient_equals_casadi_for_every_term_kind(policy_xu):
    """Target.value_and_gradient: the closed form, the default CasADi one (region prior, an expression
    term) and a mapped term (chain rule through the feature map's Jacobian), against ``evaluate``/``gradient``."""
    from planner.terms import MappedTerm

    z = ca.SX.sym("z", 2)
    phi = ca.Function("phi", [z], [ca.vertcat(z[0] + 0.3 * ca.sin(z[1]), z[1] - 0.2 * z[0] ** 2)])
    terms = [MappedTerm(InformationDensity(policy_xu), phi, name="density@phi"), RegionPrior([-1, -1], [1, 1]),
             ExpressionTerm(lambda x: -ca.sumsqr(x) * ca.cos(x[0]), name="wavy")]
    target = Target(terms, dim=2)
    X = np.random.default_rng(3).uniform(-1.5, 1.5, (30, 2))
    value, grad = target.value_and_gradient(X.T, target.parameters())
    np.testing.assert_allclose(value, target.evaluate(X), rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, target.gradient(X).T, rtol=0, atol=1e-10 * max(1.0, np.abs(grad).max()))


@pytest.mark.parametrize("boxes", [1, 2])
def test_region_prior_closed_forms_equal_casadi(boxes):
    """RegionPrior's numpy value, gradient and Hessian (one box, and a union of two) against CasADi's AD."""
    low = np.array([[-1.0, -0.5, 0.0], [0.5, -2.0, -1.0]])[:boxes]
    high = np.array([[1.0, 0.5, 2.0], [2.0, 1.0, 0.0]])[:boxes]
    term = RegionPrior(low if boxes > 1 else low[0], high if boxes > 1 else high[0], beta=0.7)
    X = np.random.default_rng(6).uniform(-3, 3, (3, 25))
    value, grad, hess = term.value_gradient_hessian(X, np.zeros(0))
    ref_value, ref_grad = _casadi_value_and_gradient(term, X)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10)
    np.testing.assert_allclose(hess, _casadi_hessians(term, X), rtol=0, atol=1e-10)
    np.testing.assert_allclose(term.value_and_gradient(X, np.zeros(0))[1], grad, rtol=0, atol=0)
    # Central differences of the values and of the gradients (bound 1e-6 relative).
    h = 1e-5
    steps = [h * e[:, None] for e in np.eye(3)]
    fd_grad = np.stack([(term.value_and_gradient(X + s, None)[0] - term.value_and_gradient(X - s, None)[0]) / (2 * h)
                        for s in steps])
    fd_hess = np.stack([(term.value_and_gradient(X + s, None)[1] - term.value_and_gradient(X - s, None)[1]) / (2 * h)
                        for s in steps], axis=1)
    np.testing.assert_allclose(grad, fd_grad, rtol=0, atol=1e-6 * max(1.0, np.abs(fd_grad).max()))
    np.testing.assert_allclose(hess, fd_hess, rtol=0, atol=1e-6 * max(1.0, np.abs(fd_hess).max()))


def test_query_numpy_hessian_equals_casadis(policy_xu, monkeypatch):
    """The multistart's numpy objective Hessian (used for large targets) against CasADi's, in IPOPT's
    ``hess_lag`` to 1e-10, and the same optima from the same starts."""
    import planner.multistart as ms

    target = Target([InformationDensity(policy_xu), RegionPrior([-1, -1], [1, 1], beta=0.5)], dim=2)
    box = BoxClearance([[0.3, 0.2]], [[0.2, 0.1]], margin=0.05, tau=1e-2)
    casadi_solver = MultiStartSolver(target, [box], [-2, -2], [2, 2])
    monkeypatch.setattr(ms, "NUMPY_HESSIAN_MIN_INSTRUCTIONS", 0)
    numpy_solver = MultiStartSolver(target, [box], [-2, -2], [2, 2])
    assert numpy_solver.numpy_hessian and not casadi_solver.numpy_hessian
    p = target.parameters()
    numpy_solver._params.set(p)
    ours_fn = numpy_solver._solver.get_function("nlp_hess_l")
    ref_fn = casadi_solver._solver.get_function("nlp_hess_l")
    rng = np.random.default_rng(9)
    for x0 in rng.uniform(-1.2, 1.2, (4, 2)):
        lam_f, lam_g = rng.uniform(0.5, 2.0), rng.normal(size=1)
        ours = np.asarray(ca.densify(ours_fn(x0, p, lam_f, lam_g)))
        ref = np.asarray(ca.densify(ref_fn(x0, p, lam_f, lam_g)))
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))
    starts = rng.uniform(-1.5, 1.5, (4, 2))
    for a, b in zip(numpy_solver.solve(starts), casadi_solver.solve(starts)):
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
        assert a.status == b.status


def test_query_numpy_hessian_names_bad_parameters(policy_xu, monkeypatch):
    import planner.multistart as ms

    target = Target([InformationDensity(policy_xu), RegionPrior([-1, -1], [1, 1])], dim=2)
    monkeypatch.setattr(ms, "NUMPY_HESSIAN_MIN_INSTRUCTIONS", 0)
    solver = MultiStartSolver(target, [], [-2, -2], [2, 2])
    p = target.parameters()
    with pytest.raises(InvalidInputError, match=f"must be {p.size} finite numbers, got {p.size - 1}"):
        solver.solve([[0.0, 0.0]], p[:-1])
    bad = p.copy()
    bad[0] = np.nan
    with pytest.raises(InvalidInputError, match="NaN or infinity"):
        solver.solve([[0.0, 0.0]], bad)


def _rollout_terms():
    """A failure-visit density, a novelty and a failure share with a few paths, states and candidates, in a
    region of extent (2, 1)."""
    from planner.terms import FailureShare, FailureVisitDensity, Novelty

    rng = np.random.default_rng(8)
    scale = np.array([2.0, 1.0])
    paths = [np.cumsum(rng.normal(0, 0.03, (60, 2)), axis=0) for _ in range(4)]
    density = FailureVisitDensity(2, reach=0.05, max_centres=300).set_paths(paths, scale)
    novelty = Novelty(2, width=0.025, max_states=200).set_states(rng.uniform(-0.3, 0.3, (80, 2)), scale)
    C = rng.uniform(-0.4, 0.4, (60, 2))
    share = FailureShare(2, width=0.1, max_candidates=80).set_candidates(C, C[:, 0] > 0, scale)
    return density, novelty, share


@pytest.mark.parametrize("which", [0, 1, 2])
def test_rollout_terms_closed_forms_equal_casadi_and_finite_differences(which):
    """The numpy value, gradient and Hessian of the failure-visit density, the novelty and the failure share
    against CasADi's AD of
    their expression and batch expression, and against central differences of the numpy values."""
    term = _rollout_terms()[which]
    p = term.parameters()
    X = np.random.default_rng(9).uniform(-0.4, 0.4, (2, 12))
    value, grad, hess = term.value_gradient_hessian(X, p)
    v2, g2 = term.value_and_gradient(X, p)
    np.testing.assert_allclose(v2, value, atol=1e-12)
    np.testing.assert_allclose(g2, grad, atol=1e-12)
    x = ca.SX.sym("x", 2)
    ps = ca.SX.sym("p", term.n_params)
    expr = term.expression(x, ps)
    h, g = ca.hessian(expr, x)
    point = ca.Function("point", [x, ps], [expr, g, h])
    Xb = ca.MX.sym("X", 2, X.shape[1])
    pb = ca.MX.sym("p", term.n_params)
    batch = ca.Function("batch", [Xb, pb], [term.batch_expression(Xb, pb)])
    np.testing.assert_allclose(np.asarray(batch(X, p)).ravel(), value, atol=1e-10)
    for n in range(X.shape[1]):
        cv, cg, ch = (np.asarray(v, dtype=float) for v in point(X[:, n], p))
        assert abs(cv.item() - value[n]) < 1e-10
        np.testing.assert_allclose(cg.ravel(), grad[:, n], rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(ch, hess[:, :, n], rtol=1e-7, atol=1e-6)

        def f(y):
            return float(term.value_and_gradient(y[:, None], p)[0][0])

        eps = 1e-6
        fd = np.array([(f(X[:, n] + eps * e) - f(X[:, n] - eps * e)) / (2 * eps) for e in np.eye(2)])
        np.testing.assert_allclose(fd, grad[:, n], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(second_differences(f, X[:, n], 1e-4), hess[:, :, n], rtol=1e-3, atol=1e-2)


def test_rollout_terms_stay_finite_far_away_and_with_no_centres():
    from planner.terms import FailureVisitDensity

    density, novelty, _ = _rollout_terms()
    far = np.array([[40.0], [-30.0]])
    value, grad, hess = density.value_gradient_hessian(far, density.parameters())
    assert value[0] == pytest.approx(np.log(density.floor)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    value, grad, hess = novelty.value_gradient_hessian(far, novelty.parameters())
    assert np.all(np.isfinite(value)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    empty = FailureVisitDensity(2)
    assert Target([empty], dim=2).evaluate(np.zeros((1, 2)))[0] == pytest.approx(np.log(empty.floor))
    value, grad, hess = empty.value_gradient_hessian(np.zeros((2, 3)), empty.parameters())
    np.testing.assert_allclose(value, np.log(empty.floor))
    assert not grad.any() and not hess.any()

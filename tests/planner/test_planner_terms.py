"""Terms and constraints of the query NLP against their numpy twins and finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from models import BGMMPolicy, renyi2
from models.errors import InvalidInputError, NotFittedError
from planner.constraints import BoxClearance, ExpressionConstraint
from planner.multistart import MultiStartSolver
from planner.target import Target
from planner.terms import ExpressionTerm, InformationDensity, RegionPrior

from _finite_differences import second_differences
from _references import casadi_hessians, casadi_value_and_gradient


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


def test_expression_term_and_breakdown():
    target = Target([ExpressionTerm(lambda x: -ca.sumsqr(x - 1), name="bowl"), RegionPrior([0, 0], [2, 2])], dim=2)
    X = np.array([[1.0, 1.0], [0.0, 2.0]])
    parts = target.evaluate_terms(X)
    np.testing.assert_allclose(parts["bowl"], [0.0, -2.0])
    np.testing.assert_allclose(parts["bowl"] + parts["region_prior"], target.evaluate(X))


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


@pytest.mark.parametrize("part", ["epistemic", "aleatoric", "total"])
def test_information_density_closed_form_gradient_equals_casadi_and_finite_differences(policy_xu, part):
    """``InformationDensity.value_and_gradient`` (numpy, reverse mode by hand) against CasADi's AD of
    ``batch_expression`` to 1e-10 (measured: 2e-15 values, 2e-13 gradients), and against central
    differences of the numpy ``renyi2`` (measured 1e-8; bound 1e-6)."""
    term = InformationDensity(policy_xu, part=part)
    X = np.random.default_rng(11).uniform(-2, 2, (2, 40))
    value, grad = term.value_and_gradient(X, term.parameters())
    ref_value, ref_grad = casadi_value_and_gradient(term, X)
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
    ref_value, ref_grad = casadi_value_and_gradient(term, Xq)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10 * max(1.0, np.abs(ref_grad).max()))


@pytest.mark.parametrize("part", ["epistemic", "aleatoric", "total"])
def test_information_density_complex_step_hessian_equals_casadi(policy_xu, part):
    """``value_gradient_hessian`` (complex step on the hand-written reverse mode, active components only)
    against CasADi's Hessian of ``batch_expression`` over all padded components, to 1e-10 (measured 1e-15
    relative), and against central differences of the closed-form gradient (bound 1e-6)."""
    term = InformationDensity(policy_xu, part=part)
    assert policy_xu.conditioner_.m_in.shape[0] < term.n_max  # some components are padding
    X = np.random.default_rng(12).uniform(-2, 2, (2, 30))
    value, grad, hess = term.value_gradient_hessian(X, term.parameters())
    ref_value, ref_grad = casadi_value_and_gradient(term, X)
    ref_hess = casadi_hessians(term, X)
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
    ref = casadi_hessians(term, Xq)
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

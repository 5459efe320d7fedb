"""The rollout-aware terms (failure-visit density, novelty, failure share): closed forms against CasADi and
finite differences, and finite far away."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner.target import Target

from _finite_differences import second_differences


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

"""The region prior p_sim: its Gaussian moments, a union of boxes, its closed forms against CasADi."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from models.errors import InvalidInputError
from planner.target import Target
from planner.terms import RegionPrior

from _references import casadi_hessians, casadi_value_and_gradient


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


@pytest.mark.parametrize("boxes", [1, 2])
def test_region_prior_closed_forms_equal_casadi(boxes):
    """RegionPrior's numpy value, gradient and Hessian (one box, and a union of two) against CasADi's AD."""
    low = np.array([[-1.0, -0.5, 0.0], [0.5, -2.0, -1.0]])[:boxes]
    high = np.array([[1.0, 0.5, 2.0], [2.0, 1.0, 0.0]])[:boxes]
    term = RegionPrior(low if boxes > 1 else low[0], high if boxes > 1 else high[0], beta=0.7)
    X = np.random.default_rng(6).uniform(-3, 3, (3, 25))
    value, grad, hess = term.value_gradient_hessian(X, np.zeros(0))
    ref_value, ref_grad = casadi_value_and_gradient(term, X)
    np.testing.assert_allclose(value, ref_value, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-10)
    np.testing.assert_allclose(hess, casadi_hessians(term, X), rtol=0, atol=1e-10)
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

"""The q fit's derivatives and targets: the chain-rule Hessian by second differences, the closed forms and numpy targets against CasADi's graph."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from models.errors import InvalidInputError, SolverError
from models.mixtures import GaussianMixture
from planner.qfit import ReverseKLFit

from _finite_differences import second_differences
from _references import numpy_kl

BOX = (np.array([-4.0, -4.0]), np.array([4.0, 4.0]))


def test_chain_rule_hessian_equals_second_differences_of_the_numpy_kl():
    """IPOPT's ``hess_lag`` (Taylor surrogate, math in ``_chain_rule_hessian``) vs finite differences.

    The reference is the numpy objective (``numpy_kl`` with the fitter's draws and a numpy
    copy of the target), differenced twice in the packed parameters ``w``; only the packing
    (``Layout.mixture``) is shared. Measured: relative error 1.6e-7 (h = 1e-4); bound 1e-6
    (factor 6.4; a wrong second-order term is O(1) off).
    """
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    # A non-quadratic target with parameters, so every second-order term of the chain rule matters.
    f = ca.Function("wavy", [x, p], [-ca.sumsqr(x - p) + ca.sin(3 * x[0]) * ca.cos(2 * x[1]) + 0.3 * x[0] ** 3])
    fitter = ReverseKLFit(f, 2, n_components=3, n_draws=6, seed=2, bounds=BOX)
    assert fitter.chain_rule_hessian
    hess_lag = fitter._solver.get_function("nlp_hess_l")
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(2):
        w = rng.normal(scale=0.5, size=fitter._layout.n_w)
        pv = rng.normal(size=2)
        lam_f = rng.uniform(0.5, 2.0)

        def wavy(X, pv=pv):
            return -np.sum((X - pv) ** 2, axis=-1) + np.sin(3 * X[..., 0]) * np.cos(2 * X[..., 1]) + 0.3 * X[..., 0] ** 3

        def kl(v, wavy=wavy):
            return numpy_kl(fitter._layout.mixture(v), fitter.draws, wavy)

        fitter._params.set(pv)  # the target's parameters, read by the callbacks
        ours = np.asarray(ca.densify(hess_lag(w, np.zeros(0), lam_f, np.zeros(0))))
        ours = np.triu(ours) + np.triu(ours, 1).T
        ref = lam_f * second_differences(kl, w, 1e-4)
        worst = max(worst, np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))
    assert worst <= 1e-6, worst


def test_target_with_a_callback_keeps_casadis_own_derivatives():
    """A target without second derivatives (a Callback) gets L-BFGS under "auto", a clear error under "exact"."""
    from planner.constraints.numeric import NumericCallback

    cb = NumericCallback("bowl", 2, 1, fun=lambda z: [-float(np.sum(z**2))], jac=lambda z: -2 * np.asarray(z)[None])
    x = ca.MX.sym("x", 2)
    f = ca.Function("bowl_target", [x], [cb(x)])
    # "auto" would pick the exact Hessian in 2-D; with no second derivatives it falls back.
    fitter = ReverseKLFit(f, 2, n_components=1, n_draws=4, seed=0, bounds=BOX, max_iter=50)
    assert not fitter.chain_rule_hessian and fitter.hessian == "limited-memory"
    res = fitter.fit(None)
    assert res.kl < res.kl_history[0]
    with pytest.raises(InvalidInputError, match="limited-memory"):
        ReverseKLFit(f, 2, n_components=1, n_draws=4, seed=0, bounds=BOX, hessian="exact")


def test_lbfgsb_non_finite_gradient_raises_solver_error():
    x = ca.SX.sym("x", 2)
    f = ca.Function("nan_grad", [x], [-ca.sumsqr(x) + ca.sqrt(ca.fmax(x[0], 0))])
    fitter = ReverseKLFit(f, 2, n_components=1, n_draws=4, bounds=BOX, hessian="limited-memory")
    init = GaussianMixture([1.0], [[-1.0, 0.0]], [0.1 * np.eye(2)])
    with pytest.raises(SolverError, match="L-BFGS-B.*not finite"):
        fitter.fit(None, init=init)


def test_batch_target_gives_the_same_fit_as_the_point_target():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("moving", [x, p], [-ca.sumsqr(x - p) + 0.2 * ca.cos(3 * x[1])])
    X, P = ca.MX.sym("X", 2, 16), ca.MX.sym("p", 2)
    batch = ca.Function("moving_batch", [X, P], [f.map(16)(X, P)])
    for hessian in ("exact", "limited-memory"):
        a = ReverseKLFit(f, 2, n_components=2, n_draws=8, seed=1, bounds=BOX, hessian=hessian).fit([0.3, -0.2])
        b = ReverseKLFit(f, 2, n_components=2, n_draws=8, seed=1, bounds=BOX, hessian=hessian,
                         batch_log_target=batch).fit([0.3, -0.2])
        assert b.kl == pytest.approx(a.kl, abs=1e-8)
        np.testing.assert_allclose(b.q.means, a.q.means, atol=1e-6)
    with pytest.raises(InvalidInputError, match="batch_log_target"):
        ReverseKLFit(f, 2, n_components=2, n_draws=4, bounds=BOX, batch_log_target=batch)


def test_closed_form_kl_and_gradient_equal_the_casadi_graph():
    """MixtureKL (numpy) against the SX graph ``mixture_terms`` it replaced in the limited-memory fit and
    CasADi's AD of it, on a non-quadratic target, to 1e-10 (measured: 1e-14); several K, D, N incl. K = 1."""
    from planner.qfit.draws import moment_matched_draws
    from planner.qfit.layout import Layout
    from planner.qfit.mixture_kl import MixtureKL
    from planner.qfit.objective import mixture_terms

    for d, k, n in [(2, 6, 8), (7, 10, 8), (3, 1, 5), (4, 3, 3)]:
        rng = np.random.default_rng(d + k)
        layout, eps = Layout(d, k), moment_matched_draws(rng, k, d, n)
        A = rng.normal(size=(d, d))
        prec = A @ A.T
        ws = ca.SX.sym("w", layout.n_w)
        Xs, coef, elogq = mixture_terms(layout, eps)(ws)
        f_sym = -0.5 * ca.sum1(Xs * ca.mtimes(ca.DM(prec), Xs)) + ca.sin(Xs[0, :])
        kl = elogq - ca.dot(coef, f_sym)
        ref = ca.Function("ref", [ws], [kl, ca.gradient(kl, ws), Xs])
        closed = MixtureKL(layout, eps)
        for _ in range(3):
            w = rng.normal(scale=0.5, size=layout.n_w)
            ref_kl, ref_grad, ref_X = (np.asarray(v) for v in ref(w))
            X = closed.points(w)
            f, g = -0.5 * np.sum(X * (prec @ X), axis=0) + np.sin(X[0]), -(prec @ X)
            g[0] += np.cos(X[0])
            value, grad = closed.value_and_gradient(w, f, g)
            np.testing.assert_allclose(X, ref_X, rtol=0, atol=1e-12)
            assert value == pytest.approx(ref_kl.item(), abs=1e-10)
            assert closed.value(w, f) == pytest.approx(value, abs=1e-12)
            np.testing.assert_allclose(grad, ref_grad.ravel(), rtol=0, atol=1e-10)


def test_limited_memory_fit_with_a_numpy_target_equals_the_casadi_target():
    """The planner's numpy ``target_value_and_gradient`` and the default (log_target mapped, CasADi
    gradient) give the same L-BFGS-B iterates."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("moving", [x, p], [-ca.sumsqr(x - p) + 0.2 * ca.cos(3 * x[1])])

    def numpy_fg(X, pv):
        value = -np.sum((X - pv[:, None]) ** 2, axis=0) + 0.2 * np.cos(3 * X[1])
        grad = -2 * (X - pv[:, None])
        grad[1] -= 0.6 * np.sin(3 * X[1])
        return value, grad

    a = ReverseKLFit(f, 2, n_components=2, n_draws=8, seed=1, bounds=BOX, hessian="limited-memory").fit([0.3, -0.2])
    b = ReverseKLFit(f, 2, n_components=2, n_draws=8, seed=1, bounds=BOX, hessian="limited-memory",
                     target_value_and_gradient=numpy_fg).fit([0.3, -0.2])
    assert b.kl == pytest.approx(a.kl, abs=1e-10)
    assert b.iterations == a.iterations
    np.testing.assert_allclose(b.q.means, a.q.means, atol=1e-8)


def test_exact_fit_nlp_functions_equal_casadis_ad_of_the_graph():
    """The exact fit's IPOPT functions (numpy callbacks: closed-form KL and gradient, chain-rule Hessian on
    the target's numpy derivatives) against CasADi's own AD of the SX graph of the same objective, to 1e-10
    (the path they replaced; measured 1e-14)."""
    from planner.qfit.objective import mixture_terms

    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    expr = -ca.sumsqr(x - p) + ca.sin(3 * x[0]) * ca.cos(2 * x[1]) + 0.3 * x[0] ** 3
    f = ca.Function("wavy", [x, p], [expr])
    fitter = ReverseKLFit(f, 2, n_components=3, n_draws=6, seed=2, bounds=BOX, hessian="exact")
    assert fitter.chain_rule_hessian
    ws, ps = ca.SX.sym("w", fitter._layout.n_w), ca.SX.sym("p", 2)
    Xs, coef, elogq = mixture_terms(fitter._layout, fitter._eps)(ws)
    kl = elogq - ca.dot(coef, f.map(Xs.shape[1])(Xs, ps))
    hess, grad = ca.hessian(kl, ws)
    ref = ca.Function("ref", [ws, ps], [kl, grad, hess])
    nlp_f = fitter._solver.get_function("nlp_grad_f")
    nlp_h = fitter._solver.get_function("nlp_hess_l")
    rng = np.random.default_rng(5)
    for _ in range(3):
        w, pv = rng.normal(scale=0.5, size=fitter._layout.n_w), rng.normal(size=2)
        fitter._params.set(pv)
        ref_kl, ref_grad, ref_hess = (np.asarray(v) for v in ref(w, pv))
        ours_kl, ours_grad = (np.asarray(v) for v in nlp_f(w, np.zeros(0)))
        ours_hess = np.asarray(ca.densify(nlp_h(w, np.zeros(0), 1.0, np.zeros(0))))
        assert ours_kl.item() == pytest.approx(ref_kl.item(), abs=1e-10)
        np.testing.assert_allclose(ours_grad.ravel(), ref_grad.ravel(), rtol=0, atol=1e-10)
        np.testing.assert_allclose(ours_hess, np.triu(ref_hess), rtol=0, atol=1e-10 * max(1.0, np.abs(ref_hess).max()))


def test_exact_fit_with_the_planners_numpy_target_equals_the_casadi_target():
    """A policy target (information density + region prior): the numpy values, gradients and Hessians of
    :class:`planner.target.Target` give the same IPOPT iterates as CasADi's derivatives of its function."""
    from models import BGMMPolicy
    from planner.target import Target
    from planner.terms import InformationDensity, RegionPrior

    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1, 200)
    X = np.column_stack([2 * t - 1, 0.6 * np.sin(3 * t)]) + 0.03 * rng.standard_normal((200, 2))
    U = np.column_stack([np.ones_like(t), np.cos(3 * t)]) + 0.05 * rng.standard_normal((200, 2))
    policy = BGMMPolicy(8, random_state=0).fit(X, U)
    target = Target([InformationDensity(policy), RegionPrior([-2, -2], [2, 2])], dim=2)
    pv = target.parameters()
    kw = dict(n_components=3, n_draws=6, seed=3, n_params=target.n_params, bounds=(np.array([-2.0, -2]), np.array([2.0, 2])),
              hessian="exact")
    a = ReverseKLFit(target.function, 2, **kw).fit(pv)
    b = ReverseKLFit(target.function, 2, target_value_and_gradient=target.value_and_gradient,
                     target_value_gradient_hessian=target.value_gradient_hessian, **kw).fit(pv)
    assert b.iterations == a.iterations
    assert b.kl == pytest.approx(a.kl, abs=1e-10)
    np.testing.assert_allclose(b.q.means, a.q.means, atol=1e-8)
    with pytest.raises(InvalidInputError, match="target_value_gradient_hessian"):
        ReverseKLFit(target.function, 2, target_value_gradient_hessian="not callable", **kw)

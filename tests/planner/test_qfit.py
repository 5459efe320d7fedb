"""Reverse-KL GMM fit (planner/qfit/, math.md §7), checked by brute force.

Every reference number is computed independently in numpy/scipy: dense grids
for the modes and the entropy, a numpy Monte Carlo evaluation of the objective with
the same draws, a scipy minimisation of that numpy objective, and second differences
of that numpy objective for IPOPT's Hessian.
"""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from models.errors import InvalidInputError, SolverError
from models.mixtures import GaussianMixture
from planner.qfit import QFitResult, ReverseKLFit

from _references import numpy_kl


# -- a known 2-D target: log p̃ = log(0.6 N(m1, S1) + 0.4 N(m2, S2)) + C -------
W_T = np.array([0.6, 0.4])
M_T = np.array([[-1.5, 0.0], [1.5, 1.0]])
S_T = np.array([[[0.16, 0.05], [0.05, 0.25]], [[0.25, -0.08], [-0.08, 0.2]]])
LOG_C = 3.0  # unknown normaliser: the fit's KL tends to -LOG_C
BOX = (np.array([-4.0, -4.0]), np.array([4.0, 4.0]))


def _casadi_log_gmm(x, weights, means, covs):
    terms = []
    for w, m, s in zip(weights, means, covs):
        prec = np.linalg.inv(s)
        d = x - ca.DM(m)
        terms.append(
            np.log(w) - 0.5 * ca.mtimes([d.T, ca.DM(prec), d])
            - 0.5 * np.log(np.linalg.det(2 * np.pi * s))
        )
    return ca.logsumexp(ca.vertcat(*terms))


def _numpy_log_target(x: np.ndarray) -> np.ndarray:
    comps = [np.log(w) + multivariate_normal(m, s).logpdf(x) for w, m, s in zip(W_T, M_T, S_T)]
    return logsumexp(np.stack(comps, axis=-1), axis=-1) + LOG_C


def _gmm_target() -> ca.Function:
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 0)
    return ca.Function("log_p", [x, p], [_casadi_log_gmm(x, W_T, M_T, S_T) + LOG_C])


@pytest.fixture(scope="module")
def gmm_fitter() -> ReverseKLFit:
    return ReverseKLFit(_gmm_target(), dim=2, n_components=6, n_draws=16, seed=0, bounds=BOX)


@pytest.fixture(scope="module")
def gmm_result(gmm_fitter) -> QFitResult:
    return gmm_fitter.fit(np.zeros(0))


# -- fitting quality -----------------------------------------------------------


def test_fit_covers_both_modes_with_their_mass(gmm_result):
    # Modes of the target on a dense grid (brute force).
    g = np.linspace(-4, 4, 401)
    xx, yy = np.meshgrid(g, g)
    grid = np.column_stack([xx.ravel(), yy.ravel()])
    logp = _numpy_log_target(grid)
    global_max = grid[np.argmax(logp)]
    left = grid[:, 0] < 0
    modes = [grid[left][np.argmax(logp[left])], grid[~left][np.argmax(logp[~left])]]
    assert np.allclose(global_max, modes[0])

    q = gmm_result.q
    # A high-weight component sits near the global maximum.
    near_max = np.linalg.norm(q.means - global_max, axis=1) < 0.4
    assert np.max(q.weights[near_max], initial=0.0) > 0.2
    # Each mode gets (about) its share of the mass: with K >= 2 the reverse-KL
    # optimum is q = p, up to the Monte Carlo error of 16 draws per component.
    for mode, mass in zip(modes, W_T):
        near = np.linalg.norm(q.means - mode, axis=1) < 1.0
        assert abs(q.weights[near].sum() - mass) < 0.1


def test_kl_versus_the_exact_answer(gmm_fitter, gmm_result):
    # KL(q || p̃) = KL(q || p) - log C >= -log C, with equality for q = p. On the
    # fixed draws q = p (each component split in three) scores exactly -log C
    # (log q - log p̃ is constant), so the fit must do at least as well there;
    # it can do a little better by fitting the draws' noise.
    q_true = GaussianMixture(np.repeat(W_T / 3, 3), np.repeat(M_T, 3, axis=0), np.repeat(S_T, 3, axis=0))
    assert gmm_fitter.kl_estimate(q_true, np.zeros(0)) == pytest.approx(-LOG_C, abs=1e-9)
    assert -LOG_C - 0.5 < gmm_result.kl <= -LOG_C + 1e-9
    # Fresh Monte Carlo: the true KL(q || p) of the fit is small.
    x = gmm_result.q.sample(20000, np.random.default_rng(7))
    true_kl = np.mean(gmm_result.q.logpdf(x) - (_numpy_log_target(x) - LOG_C))
    assert 0.0 <= true_kl < 0.4  # 16 draws per component: the fit also fits their noise


def test_objective_decreases(gmm_result):
    hist = np.array(gmm_result.kl_history)
    assert len(hist) == 3
    assert np.all(np.diff(hist) <= 1e-12)
    assert hist[-1] < hist[0] - 1.0
    assert gmm_result.kl == hist[-1]


def test_kl_equals_numpy_monte_carlo_with_same_draws(gmm_fitter, gmm_result):
    eps = gmm_fitter.draws
    assert eps.shape == (6, 16, 2)
    assert gmm_result.kl == pytest.approx(numpy_kl(gmm_result.q, eps, _numpy_log_target), abs=1e-8)
    # Also at an arbitrary (unfitted) mixture.
    q0 = gmm_fitter.init_from_bounds(*BOX, np.random.default_rng(3))
    assert gmm_fitter.kl_estimate(q0, np.zeros(0)) == pytest.approx(
        numpy_kl(q0, eps, _numpy_log_target), abs=1e-8
    )


def test_entropy_and_json(gmm_result):
    # H2 = -log ∫ q² by a dense grid (spacing 0.02, far below every component's width)
    a = np.linspace(-6, 6, 601)
    pts = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
    h2_grid = -np.log(np.sum(np.exp(2 * gmm_result.q.logpdf(pts))) * (a[1] - a[0]) ** 2)
    # measured: 8e-14 (narrowest component std 0.056 = 2.8 grid steps); bound 1e-10, the
    # float round-off floor of the 360k-term sum with a factor ~10
    assert gmm_result.entropy == pytest.approx(h2_grid, abs=1e-10)
    d = json.loads(json.dumps(gmm_result.to_dict()))
    assert np.allclose(d["q"]["means"], gmm_result.q.means)
    assert d["kl_history"] == list(gmm_result.kl_history)
    assert set(d) == {"q", "kl", "kl_history", "entropy", "iterations", "status", "seconds"}


def test_warm_start_converges_in_fewer_iterations(gmm_fitter, gmm_result):
    warm = gmm_fitter.fit(np.zeros(0), init=gmm_result.q)
    assert warm.iterations < gmm_result.iterations
    assert warm.kl <= gmm_result.kl + 1e-9


# -- single Gaussian: reverse KL by a Gaussian is exact ------------------------

M_G = np.array([0.7, -0.4])
S_G = np.array([[0.5, 0.2], [0.2, 0.3]])


def _gaussian_fitter(n_draws: int, **kwargs) -> ReverseKLFit:
    x = ca.SX.sym("x", 2)
    d = x - ca.DM(M_G)
    f = ca.Function("log_n", [x], [-0.5 * ca.mtimes([d.T, ca.DM(np.linalg.inv(S_G)), d])])
    return ReverseKLFit(f, dim=2, n_components=1, n_draws=n_draws, seed=1, bounds=BOX, **kwargs)


def test_single_gaussian_recovered_exactly():
    # For a Gaussian target the fixed-draw objective depends on the draws only
    # through their mean and second moment, which are standardised (0 and I),
    # so the minimiser is the target itself, not just within Monte Carlo error.
    fitter = _gaussian_fitter(16)
    eps = fitter.draws[0]
    assert np.allclose(eps.mean(axis=0), 0.0, atol=1e-12)
    assert np.allclose(eps.T @ eps / 16, np.eye(2), atol=1e-12)
    res = fitter.fit(None)
    assert np.allclose(res.q.means[0], M_G, atol=1e-6)
    assert np.allclose(res.q.covariances[0], S_G, atol=1e-6)
    # KL(q || p̃) = -log Z at the optimum, Z = ∫ exp(-½ dᵀ S⁻¹ d) = sqrt(det(2π S)).
    assert res.kl == pytest.approx(-0.5 * np.log(np.linalg.det(2 * np.pi * S_G)), abs=1e-8)


def test_single_gaussian_matches_scipy_minimiser_of_numpy_objective():
    fitter = _gaussian_fitter(16)
    res = fitter.fit(None)
    eps = fitter.draws[0]
    prec = np.linalg.inv(S_G)

    def objective(theta):
        mu, chol = theta[:2], np.array([[np.exp(theta[2]), 0.0], [theta[4], np.exp(theta[3])]])
        x = mu + eps @ chol.T
        logq = multivariate_normal(mu, chol @ chol.T).logpdf(x)
        d = x - M_G
        return np.mean(logq + 0.5 * np.einsum("ni,ij,nj->n", d, prec, d))

    ref = minimize(objective, np.zeros(5), method="BFGS", options={"gtol": 1e-10}).x
    ref_chol = np.array([[np.exp(ref[2]), 0.0], [ref[4], np.exp(ref[3])]])
    assert np.allclose(res.q.means[0], ref[:2], atol=1e-5)
    assert np.allclose(res.q.covariances[0], ref_chol @ ref_chol.T, atol=1e-5)
    assert res.kl == pytest.approx(objective(ref), abs=1e-8)


# -- the NLP parameter p, determinism ------------------------------------------


@pytest.fixture(scope="module")
def moving_target_fitter() -> ReverseKLFit:
    # log p̃(x; p) = -|x - p|² / (2 · 0.3²): the mode is at p.
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("moving", [x, p], [-ca.sumsqr(x - p) / (2 * 0.3**2)])
    return ReverseKLFit(f, dim=2, n_components=2, n_draws=8, seed=4, bounds=BOX)


def test_parameters_move_the_fit(moving_target_fitter):
    p1, p2 = np.array([-1.0, 0.5]), np.array([2.0, -1.5])
    first = moving_target_fitter.fit(p1)
    assert np.allclose(first.q.mean(), p1, atol=0.3)  # Monte Carlo error of 8 draws
    # The target is g(x - p): from the translated start, the fit at p2 is the
    # fit at p1 translated (the box is not active).
    shifted = GaussianMixture(first.q.weights, first.q.means + (p2 - p1), first.q.covariances)
    second = moving_target_fitter.fit(p2, init=shifted)
    assert np.allclose(second.q.means, first.q.means + (p2 - p1), atol=1e-5)
    assert np.allclose(second.q.covariances, first.q.covariances, atol=1e-5)
    assert second.kl == pytest.approx(first.kl, abs=1e-8)


def test_same_seed_identical_result(moving_target_fitter):
    p = np.array([0.3, 0.2])
    a = moving_target_fitter.fit(p)
    b = moving_target_fitter.fit(p)
    x, pp = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("moving", [x, pp], [-ca.sumsqr(x - pp) / (2 * 0.3**2)])
    c = ReverseKLFit(f, dim=2, n_components=2, n_draws=8, seed=4, bounds=BOX).fit(p)
    for r in (b, c):
        assert np.array_equal(r.q.means, a.q.means)
        assert np.array_equal(r.q.covariances, a.q.covariances)
        assert np.array_equal(r.q.weights, a.q.weights)
        assert r.kl_history == a.kl_history
    other = ReverseKLFit(f, dim=2, n_components=2, n_draws=8, seed=5, bounds=BOX)
    assert not np.array_equal(other.draws, moving_target_fitter.draws)


def test_frozen_weights_only_and_limited_memory():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("moving", [x, p], [-ca.sumsqr(x - p) / (2 * 0.3**2)])
    frozen = ReverseKLFit(f, 2, n_components=2, n_draws=8, seed=4, bounds=BOX, free_weights=False)
    init = GaussianMixture([0.3, 0.7], [[-1.0, 0.0], [1.0, 0.0]], np.tile(0.2 * np.eye(2), (2, 1, 1)))
    res = frozen.fit(np.zeros(2), init=init)
    assert len(res.kl_history) == 2
    assert np.allclose(res.q.weights, [0.3, 0.7])
    # Limited-memory reaches the same (unique) optimum for a Gaussian target.
    lbfgs = _gaussian_fitter(16, hessian="limited-memory", max_iter=300).fit(None)
    assert lbfgs.kl < lbfgs.kl_history[0]
    assert np.allclose(lbfgs.q.means[0], M_G, atol=1e-4)
    assert np.allclose(lbfgs.q.covariances[0], S_G, atol=1e-4)


def test_init_from_bounds_is_a_latin_hypercube(gmm_fitter):
    low, high = np.array([-1.0, 0.0]), np.array([3.0, 2.0])
    q = gmm_fitter.init_from_bounds(low, high, np.random.default_rng(0))
    k = gmm_fitter.n_components
    strata = np.floor((q.means - low) / (high - low) * k).astype(int)
    for axis in range(2):
        assert sorted(strata[:, axis]) == list(range(k))
    std = (high - low) / (2 * k ** 0.5)
    assert np.allclose(q.covariances, np.diag(std**2))
    assert np.allclose(q.weights, 1 / k)


# -- errors --------------------------------------------------------------------


def test_bad_input_raises_clear_errors(gmm_fitter, moving_target_fitter):
    wrong_dim = GaussianMixture(np.full(6, 1 / 6), np.zeros((6, 3)), np.tile(np.eye(3), (6, 1, 1)))
    with pytest.raises(InvalidInputError, match="6 components of dimension 2"):
        gmm_fitter.fit(np.zeros(0), init=wrong_dim)
    wrong_k = GaussianMixture([0.5, 0.5], np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1)))
    with pytest.raises(InvalidInputError, match="6 components"):
        gmm_fitter.fit(np.zeros(0), init=wrong_k)
    with pytest.raises(InvalidInputError, match="NaN"):
        moving_target_fitter.fit(np.array([np.nan, 0.0]))
    with pytest.raises(InvalidInputError, match="2 entries"):
        moving_target_fitter.fit(np.zeros(3))
    with pytest.raises(InvalidInputError, match="n_components"):
        ReverseKLFit(_gmm_target(), dim=2, n_components=0)
    with pytest.raises(InvalidInputError, match=r"\(3, 1\) column"):
        ReverseKLFit(_gmm_target(), dim=3)
    with pytest.raises(InvalidInputError, match="hessian"):
        ReverseKLFit(_gmm_target(), dim=2, hessian="newton")
    with pytest.raises(InvalidInputError, match="casadi.Function"):
        ReverseKLFit(lambda x: x, dim=2)
    with pytest.raises(InvalidInputError, match="needs init"):
        ReverseKLFit(_gmm_target(), dim=2, n_components=1, n_draws=2).fit(np.zeros(0))


def test_iteration_limit_is_recorded_not_raised(gmm_fitter):
    short = ReverseKLFit(_gmm_target(), 2, n_components=2, n_draws=4, bounds=BOX, max_iter=2)
    res = short.fit(np.zeros(0))
    assert res.status == "Maximum_Iterations_Exceeded; Maximum_Iterations_Exceeded"
    assert res.iterations == 4
    assert res.kl_history[-1] <= res.kl_history[0]


def test_invalid_number_raises_solver_error():
    # Finite value everywhere, NaN gradient wherever x0 < 0:
    # d/dx sqrt(max(x0, 0)) = 0 · 1/(2·sqrt(0)) = 0 · inf.
    x = ca.SX.sym("x", 2)
    f = ca.Function("nan_grad", [x], [-ca.sumsqr(x) + ca.sqrt(ca.fmax(x[0], 0))])
    fitter = ReverseKLFit(f, 2, n_components=1, n_draws=4, bounds=BOX)
    init = GaussianMixture([1.0], [[-1.0, 0.0]], [0.1 * np.eye(2)])
    with pytest.raises(SolverError, match="Invalid_Number_Detected"):
        fitter.fit(None, init=init)



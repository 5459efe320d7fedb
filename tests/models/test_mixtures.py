"""Gaussian and Student-t mixtures against scipy, Monte Carlo and dense grids."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats
from scipy.special import logsumexp

from models import GaussianMixture, ScaledCovariances, StudentTMixture


def random_spd(rng, d, scale=1.0):
    a = rng.standard_normal((d, d))
    return scale * (a @ a.T / d + 0.3 * np.eye(d))


def random_gmm(rng, k, d, spread=2.0, scale=1.0):
    w = rng.dirichlet(np.full(k, 2.0))
    m = spread * rng.standard_normal((k, d))
    c = np.stack([random_spd(rng, d, scale) for _ in range(k)])
    return w, m, c


def mixture_moments(w, m, c):
    """Mean and covariance of a mixture with component means ``m`` and covariances ``c``."""
    mean = w @ m
    second = np.einsum("k,kij->ij", w, c + np.einsum("ki,kj->kij", m, m))
    return mean, second - np.outer(mean, mean)


def assert_moments_within_mc_error(x, mean, cov, n_sigma=5.0):
    """Sample mean and covariance of ``x`` agree with ``mean``/``cov`` within ``n_sigma`` MC standard errors."""
    n = x.shape[0]
    xm = x.mean(axis=0)
    se_mean = x.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(xm - mean) < n_sigma * se_mean), (xm, mean, se_mean)
    c = x - xm
    prod = np.einsum("ni,nj->nij", c, c)
    se_cov = prod.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(prod.mean(axis=0) - cov) < n_sigma * se_cov + 1e-12), (prod.mean(axis=0), cov)


def trapezoid_weights(grid):
    h = np.diff(grid)
    wts = np.zeros_like(grid)
    wts[:-1] += h / 2
    wts[1:] += h / 2
    return wts


# --------------------------------------------------------------------------- Gaussian mixture


class TestGaussianMixtureDensity:
    @pytest.mark.parametrize("d", [1, 2, 4])
    def test_logpdf_matches_scipy_sum(self, d):
        rng = np.random.default_rng(d)
        w, m, c = random_gmm(rng, 3, d)
        X = rng.standard_normal((50, d)) * 3
        expected = np.log(sum(w[k] * stats.multivariate_normal(m[k], c[k]).pdf(X).reshape(-1) for k in range(3)))
        assert_allclose(GaussianMixture(w, m, c).logpdf(X), expected, rtol=1e-10, atol=1e-12)

    def test_component_logpdf_matches_scipy(self):
        rng = np.random.default_rng(1)
        w, m, c = random_gmm(rng, 4, 3)
        X = rng.standard_normal((20, 3))
        comp = GaussianMixture(w, m, c).component_logpdf(X)
        for k in range(4):
            assert_allclose(comp[:, k], stats.multivariate_normal(m[k], c[k]).logpdf(X), rtol=1e-10)

    def test_structured_covariances_equal_materialised(self):
        rng = np.random.default_rng(2)
        w, m, c = random_gmm(rng, 3, 2)
        s = np.array([0.5, 2.0, 3.0])
        g1 = GaussianMixture(w, m, ScaledCovariances(c, s))
        g2 = GaussianMixture(w, m, s[:, None, None] * c)
        X = rng.standard_normal((10, 2))
        assert_allclose(g1.logpdf(X), g2.logpdf(X), rtol=1e-12)

    def test_constructor_does_not_freeze_or_alias_caller_arrays(self):
        rng = np.random.default_rng(3)
        w, m, c = random_gmm(rng, 2, 2)
        g = GaussianMixture(w, m, c)
        assert m.flags.writeable and c.flags.writeable and w.flags.writeable
        before = g.logpdf(np.zeros((1, 2)))
        m[:] = 100.0
        assert_allclose(g.logpdf(np.zeros((1, 2))), before)


class TestGaussianMixtureSampling:
    def test_sample_moments(self):
        rng = np.random.default_rng(10)
        w, m, c = random_gmm(rng, 3, 3)
        x = GaussianMixture(w, m, c).sample(100_000, rng=11)
        assert x.shape == (100_000, 3)
        mean, cov = mixture_moments(w, m, c)
        assert_moments_within_mc_error(x, mean, cov)

    def test_sample_component_frequencies(self):
        # Well-separated components: the share of draws near each mean is its weight.
        w = np.array([0.2, 0.5, 0.3])
        m = np.array([[-100.0], [0.0], [100.0]])
        c = np.ones((3, 1, 1))
        n = 50_000
        x = GaussianMixture(w, m, c).sample(n, rng=0)[:, 0]
        share = np.array([np.mean(np.abs(x - mu) < 20) for mu in m[:, 0]])
        assert np.all(np.abs(share - w) < 5 * np.sqrt(w * (1 - w) / n))


class TestGaussianMixtureMarginalCondition:
    def test_hand_checked_2x2(self):
        # One component, mean (1, 2), covariance [[2, 1], [1, 3]].
        g = GaussianMixture([1.0], [[1.0, 2.0]], [[[2.0, 1.0], [1.0, 3.0]]])
        mx = g.marginal([0])
        assert_allclose(mx.means, [[1.0]])
        assert_allclose(mx.covariances, [[[2.0]]])
        mu = g.marginal([1])
        assert_allclose(mu.means, [[2.0]])
        assert_allclose(mu.covariances, [[[3.0]]])
        # x0 = 3: mean 2 + (1/2)(3 - 1) = 3, variance 3 - 1·1/2 = 2.5.
        cond = g.condition([0], [3.0])
        assert_allclose(cond.means, [[3.0]])
        assert_allclose(cond.covariances, [[[2.5]]])
        assert_allclose(cond.weights, [1.0])
        # x1 = 0: mean 1 + (1/3)(0 - 2) = 1/3, variance 2 - 1/3 = 5/3.
        cond = g.condition([1], [0.0])
        assert_allclose(cond.means, [[1.0 / 3.0]])
        assert_allclose(cond.covariances, [[[5.0 / 3.0]]])

    def test_hand_checked_gate(self):
        # Two 2-D components with unit variance in x: w_k(x) ∝ w_k N(x | m_k, 1).
        c = np.array([[[1.0, 0.5], [0.5, 1.0]], [[1.0, -0.5], [-0.5, 1.0]]])
        g = GaussianMixture([0.25, 0.75], [[0.0, 0.0], [2.0, 1.0]], c)
        cond = g.condition([0], [1.5])
        a = 0.25 * np.exp(-0.5 * 1.5**2)
        b = 0.75 * np.exp(-0.5 * 0.5**2)
        assert_allclose(cond.weights, [a / (a + b), b / (a + b)], rtol=1e-12)
        assert_allclose(cond.means[:, 0], [0.5 * 1.5, 1.0 - 0.5 * (1.5 - 2.0)], rtol=1e-12)
        assert_allclose(cond.covariances[:, 0, 0], [0.75, 0.75], rtol=1e-12)

    @pytest.mark.parametrize("idx", [[0], [2], [0, 2], [3, 1]])
    def test_condition_is_joint_over_marginal(self, idx):
        rng = np.random.default_rng(20 + len(idx))
        w, m, c = random_gmm(rng, 3, 4)
        g = GaussianMixture(w, m, c)
        idx = np.asarray(idx)
        out = np.setdiff1d(np.arange(4), idx)
        for _ in range(3):
            v = rng.standard_normal(len(idx)) * 2
            cond = g.condition(idx, v)
            U = rng.standard_normal((7, len(out))) * 2
            joint_pts = np.empty((7, 4))
            joint_pts[:, idx] = v
            joint_pts[:, out] = U
            expected = g.logpdf(joint_pts) - g.marginal(idx).logpdf(v[None])
            assert_allclose(cond.logpdf(U), expected, rtol=1e-9, atol=1e-10)

    def test_marginal_integrates_joint_on_grid(self):
        rng = np.random.default_rng(30)
        w, m, c = random_gmm(rng, 3, 2, spread=1.0)
        g = GaussianMixture(w, m, c)
        y = np.linspace(-15, 15, 6001)
        xs = np.array([-1.3, 0.0, 0.7, 2.1])
        pts = np.stack(np.meshgrid(xs, y, indexing="ij"), axis=-1).reshape(-1, 2)
        dens = np.exp(g.logpdf(pts)).reshape(len(xs), len(y))
        integral = dens @ trapezoid_weights(y)
        assert_allclose(np.exp(g.marginal([0]).logpdf(xs[:, None])), integral, rtol=1e-8)

    def test_batched_marginal_matches_elements(self):
        rng = np.random.default_rng(31)
        w = rng.dirichlet(np.ones(3), size=4)
        m = rng.standard_normal((4, 3, 3))
        c = np.stack([np.stack([random_spd(rng, 3) for _ in range(3)]) for _ in range(4)])
        g = GaussianMixture(w, m, c)
        mb = g.marginal([2, 0])
        for b in range(4):
            e = g[b].marginal([2, 0])
            assert_allclose(mb[b].means, e.means)
            assert_allclose(mb[b].covariances, e.covariances)


class TestGaussianMixtureProduct:
    def test_product_1d_matches_grid(self):
        rng = np.random.default_rng(40)
        w, m, c = random_gmm(rng, 3, 1, spread=2.0)
        g = GaussianMixture(w, m, c)
        mu_s, var_s = np.array([1.5]), np.array([[0.8]])
        prod = g.product(mu_s, var_s)
        u = np.linspace(-20, 20, 40_001)
        raw = np.exp(g.logpdf(u[:, None]) + stats.norm(mu_s[0], np.sqrt(var_s[0, 0])).logpdf(u))
        expected = raw / (raw @ trapezoid_weights(u))
        got = np.exp(prod.logpdf(u[:, None]))
        assert_allclose(got, expected, rtol=1e-7, atol=1e-12)
        assert abs(got @ trapezoid_weights(u) - 1.0) < 1e-9

    def test_product_2d_matches_grid(self):
        rng = np.random.default_rng(41)
        w, m, c = random_gmm(rng, 3, 2, spread=1.5)
        g = GaussianMixture(w, m, c)
        mu_s, cov_s = np.array([0.5, -0.5]), np.array([[1.0, 0.3], [0.3, 0.6]])
        prod = g.product(mu_s, cov_s)
        a = np.linspace(-12, 12, 481)
        pts = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
        raw = np.exp(g.logpdf(pts) + stats.multivariate_normal(mu_s, cov_s).logpdf(pts))
        cell = (a[1] - a[0]) ** 2
        expected = raw / (raw.sum() * cell)
        got = np.exp(prod.logpdf(pts))
        assert np.max(np.abs(got - expected)) < 1e-6 * got.max()

    def test_product_with_broad_expert_is_nearly_the_mixture(self):
        rng = np.random.default_rng(42)
        w, m, c = random_gmm(rng, 2, 2)
        g = GaussianMixture(w, m, c)
        prod = g.product(np.zeros(2), 1e10 * np.eye(2))
        assert_allclose(prod.means, m, atol=1e-7)
        assert_allclose(prod.covariances, c, atol=1e-7)
        assert_allclose(prod.weights, w, atol=1e-7)

    def test_batched_product_equals_per_element(self):
        rng = np.random.default_rng(43)
        B, K, D = 5, 3, 2
        w = rng.dirichlet(np.ones(K), size=B)
        m = rng.standard_normal((B, K, D))
        c = np.stack([np.stack([random_spd(rng, D) for _ in range(K)]) for _ in range(B)])
        mu_s = rng.standard_normal((B, D))
        cov_s = random_spd(rng, D)
        batched = GaussianMixture(w, m, c).product(mu_s, cov_s)
        for b in range(B):
            single = GaussianMixture(w[b], m[b], c[b]).product(mu_s[b], cov_s)
            assert_allclose(batched.weights[b], single.weights, rtol=1e-12)
            assert_allclose(batched.means[b], single.means, rtol=1e-12)
            assert_allclose(batched.covariances[b], single.covariances, rtol=1e-12)

    def test_unbatched_mixture_times_batched_expert(self):
        rng = np.random.default_rng(45)
        w, m, c = random_gmm(rng, 3, 2)
        g = GaussianMixture(w, m, c)
        mu_s = rng.standard_normal((4, 2))
        batched = g.product(mu_s, np.eye(2))
        assert batched.batch_shape == (4,) and batched.covariances.shape == (4, 3, 2, 2)
        for b in range(4):
            single = g.product(mu_s[b], np.eye(2))
            assert_allclose(batched[b].weights, single.weights, rtol=1e-12)
            assert_allclose(batched[b].means, single.means, rtol=1e-12)
            assert_allclose(batched[b].covariances, single.covariances, rtol=1e-12)

    def test_batched_structured_product_equals_per_element(self):
        rng = np.random.default_rng(44)
        B, K, D = 4, 3, 2
        bases = np.stack([random_spd(rng, D) for _ in range(K)])
        scales = rng.uniform(0.2, 3.0, (B, K))
        w = rng.dirichlet(np.ones(K), size=B)
        m = rng.standard_normal((B, K, D))
        mu_s = rng.standard_normal((B, D))
        batched = GaussianMixture(w, m, ScaledCovariances(bases, scales)).product(mu_s, np.eye(D))
        for b in range(B):
            dense = GaussianMixture(w[b], m[b], scales[b][:, None, None] * bases).product(mu_s[b], np.eye(D))
            assert_allclose(batched.means[b], dense.means, rtol=1e-12)
            assert_allclose(batched.covariances[b], dense.covariances, rtol=1e-12)
            assert_allclose(batched.weights[b], dense.weights, rtol=1e-12)


# --------------------------------------------------------------------------- Student-t mixture


def random_tmix(rng, k, d, dof_range=(3.0, 12.0)):
    w, m, s = random_gmm(rng, k, d)
    v = rng.uniform(*dof_range, size=k)
    return w, m, s, v


class TestStudentTMixture:
    @pytest.mark.parametrize("d", [1, 2, 5])
    def test_logpdf_matches_scipy(self, d):
        rng = np.random.default_rng(100 + d)
        w, m, s, v = random_tmix(rng, 3, d)
        X = rng.standard_normal((40, d)) * 4
        comp = np.stack(
            [stats.multivariate_t(loc=m[k], shape=s[k], df=v[k]).logpdf(X).reshape(-1) for k in range(3)], axis=1
        )
        t = StudentTMixture(w, m, s, v)
        assert_allclose(t.component_logpdf(X), comp, rtol=1e-10)
        assert_allclose(t.logpdf(X), logsumexp(comp + np.log(w), axis=1), rtol=1e-10)

    def test_sample_moments(self):
        rng = np.random.default_rng(110)
        # dofs > 8 so that the fourth moments (and hence the MC error of the covariance) are finite.
        w, m, s, v = random_tmix(rng, 3, 2, dof_range=(9.0, 15.0))
        x = StudentTMixture(w, m, s, v).sample(200_000, rng=111)
        mean, cov = mixture_moments(w, m, (v / (v - 2))[:, None, None] * s)
        assert_moments_within_mc_error(x, mean, cov)

    def test_sample_is_heavy_tailed_like_scipy(self):
        # One 1-D component with ν = 3: the tail probability P(|x| > 5) matches scipy's t.
        n = 200_000
        x = StudentTMixture([1.0], [[0.0]], [[[1.0]]], [3.0]).sample(n, rng=5)[:, 0]
        p = 2 * stats.t(df=3).sf(5.0)
        assert abs(np.mean(np.abs(x) > 5.0) - p) < 5 * np.sqrt(p * (1 - p) / n)

    @pytest.mark.parametrize("keep", [0, 1])
    def test_marginal_integrates_joint(self, keep):
        rng = np.random.default_rng(120 + keep)
        w, m, s, v = random_tmix(rng, 3, 2, dof_range=(2.5, 8.0))
        t = StudentTMixture(w, m, s, v)
        # Heavy tails: integrate over y = tan θ, θ ∈ (-π/2, π/2), so the whole real line is covered.
        theta = np.linspace(-np.pi / 2, np.pi / 2, 40_001)[1:-1]
        y = np.tan(theta)
        jac = 1.0 / np.cos(theta) ** 2
        xs = np.array([-2.0, 0.1, 1.7])
        integral = []
        for x in xs:
            pts = np.empty((len(y), 2))
            pts[:, keep] = x
            pts[:, 1 - keep] = y
            integral.append(np.exp(t.logpdf(pts)) * jac @ trapezoid_weights(theta))
        marg = t.marginal([keep])
        assert_allclose(np.exp(marg.logpdf(xs[:, None])), integral, rtol=1e-6)
        assert_allclose(marg.dofs, v)

    def test_moment_matched_covariances(self):
        rng = np.random.default_rng(130)
        w, m, s, v = random_tmix(rng, 2, 2, dof_range=(9.0, 12.0))
        mm = StudentTMixture(w, m, s, v).moment_matched()
        for k in range(2):
            x = stats.multivariate_t(loc=m[k], shape=s[k], df=v[k]).rvs(size=200_000, random_state=k)
            assert_moments_within_mc_error(x, m[k], mm.covariances[k])
        assert_allclose(mm.weights, w)
        assert_allclose(mm.means, m)

    def test_constructor_does_not_freeze_caller_arrays(self):
        rng = np.random.default_rng(140)
        w, m, s, v = random_tmix(rng, 2, 2)
        StudentTMixture(w, m, s, v)
        assert all(a.flags.writeable for a in (w, m, s, v))

"""The BGMM policy (math.md §1–4): predictive vs Monte Carlo over the posterior, exact conditioning,
uncertainty split, moment matching, and the Gaussian limit against gmr."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from models import BGMMPolicy, StudentTMixture, TMixtureConditioner, renyi2


def mixture_cov(w, m, c):
    mean = w @ m
    return np.einsum("k,kij->ij", w, c + np.einsum("ki,kj->kij", m, m)) - np.outer(mean, mean)


# --------------------------------------------------------------------------- §1 predictive


class TestPredictive:
    def test_default_dof_prior_and_pruning(self, policy_2d, smooth_data):
        bgmm = policy_2d.bgmm_
        D = 3
        assert bgmm.degrees_of_freedom_prior_ == D + 1
        grown = bgmm.degrees_of_freedom_ - bgmm.degrees_of_freedom_prior_
        kept = policy_2d.kept_components_
        assert_allclose(np.flatnonzero(grown >= 0.5), kept)
        assert len(kept) < bgmm.n_components  # this fixture prunes one component
        pred = policy_2d.predictive_
        assert_allclose(pred.weights, bgmm.weights_[kept] / bgmm.weights_[kept].sum())
        assert_allclose(pred.dofs, bgmm.degrees_of_freedom_[kept] + 1 - D)
        assert np.all(pred.dofs > 2)
        assert policy_2d.n_states_ == 2 and policy_2d.n_actions_ == 1 and policy_2d.n_samples_ == len(smooth_data[0])

    def test_components_match_monte_carlo_over_posterior(self, policy_2d):
        """St(ξ | m_k, S_k, ν'_k) = E_{Λ ~ W(W_k, ν_k), μ ~ N(m_k, (β_k Λ)⁻¹)} N(ξ | μ, Λ⁻¹)."""
        bgmm = policy_2d.bgmm_
        pred = policy_2d.predictive_
        D = 3
        n = 20_000
        rng = np.random.default_rng(0)
        for j, k in enumerate(policy_2d.kept_components_):
            nu, beta, m = bgmm.degrees_of_freedom_[k], bgmm.mean_precision_[k], bgmm.means_[k]
            # sklearn: covariances_[k] · ν_k = W_k⁻¹.
            W = np.linalg.inv(nu * bgmm.covariances_[k])
            lam = stats.wishart(df=nu, scale=W).rvs(size=n, random_state=rng)
            L = np.linalg.cholesky(lam)  # Λ = L Lᵀ
            z = rng.standard_normal((n, D, 1))
            mu = m + np.linalg.solve(np.swapaxes(L, 1, 2), z)[..., 0] / np.sqrt(beta)  # cov (β Λ)⁻¹
            std = np.sqrt(np.diag(pred.scales[j]))
            offsets = np.array([[0, 0, 0], [1, 0, 0], [0, -1.5, 0], [0.5, 0.5, 2.0], [-2, 1, -1]])
            xi = m + offsets * std
            diff = xi[None, :, :] - mu[:, None, :]  # (n, P, D)
            y = np.einsum("nji,npj->npi", L, diff)  # Lᵀ (ξ - μ)
            logdet_half = np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), axis=1)
            dens = np.exp(-0.5 * D * np.log(2 * np.pi) + logdet_half[:, None] - 0.5 * np.sum(y * y, axis=-1))
            mc, se = dens.mean(axis=0), dens.std(axis=0) / np.sqrt(n)
            exact = np.exp(pred.component_logpdf(xi)[:, j])
            assert np.all(np.abs(mc - exact) < 5 * se), (k, mc, exact, se)

    def test_scale_factor_one_plus_beta_over_beta_at_low_beta(self):
        """(1 + β)/β, pinned: one component fitted on 10 points (β = 11, factor 1.09).

        Monte Carlo over the posterior as above, 100k draws, at the component's centre, where
        the density is sharpest: measured |MC - exact| = 1.4 SE (relative SE 1.2e-3); bound
        5 SE. Without the factor the error is 119 SE; asserted > 50 SE.
        """
        rng = np.random.default_rng(0)
        X = rng.uniform(-1, 1, (10, 2))
        U = np.sin(2 * X[:, :1]) + 0.5 * X[:, 1:] + 0.1 * rng.standard_normal((10, 1))
        policy = BGMMPolicy(1, random_state=0).fit(X, U)
        bgmm, pred = policy.bgmm_, policy.predictive_
        nu, beta, m = bgmm.degrees_of_freedom_[0], bgmm.mean_precision_[0], bgmm.means_[0]
        assert beta < 12
        D, n = 3, 100_000
        lam = stats.wishart(df=nu, scale=np.linalg.inv(nu * bgmm.covariances_[0])).rvs(size=n, random_state=rng)
        L = np.linalg.cholesky(lam)
        mu = m + np.linalg.solve(np.swapaxes(L, 1, 2), rng.standard_normal((n, D, 1)))[..., 0] / np.sqrt(beta)
        y = np.einsum("nji,nj->ni", L, m - mu)
        dens = np.exp(-0.5 * D * np.log(2 * np.pi) + np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), axis=1)
                      - 0.5 * np.sum(y * y, axis=1))
        mc, se = dens.mean(), dens.std() / np.sqrt(n)
        exact = np.exp(pred.component_logpdf(m[None])[0, 0])
        assert abs(mc - exact) < 5 * se
        without = stats.multivariate_t(loc=m, shape=pred.scales[0] * beta / (1 + beta), df=pred.dofs[0]).pdf(m)
        assert abs(mc - without) > 50 * se

    def test_dirichlet_distribution_prior_weights(self, smooth_data):
        p = BGMMPolicy(4, random_state=1, weight_concentration_prior_type="dirichlet_distribution").fit(*smooth_data)
        alpha = p.bgmm_.weight_concentration_[p.kept_components_]
        assert_allclose(p.predictive_.weights, alpha / alpha.sum(), rtol=1e-10)

    def test_predictive_density_normalised(self, policy_2d):
        # ∫ p(ξ) dξ = 1 by importance sampling from the (heavier-tailed) predictive itself is trivial;
        # instead check the state marginal integrates to 1 on a dense 2-D grid.
        a = np.linspace(-8, 8, 401)
        pts = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
        mass = np.exp(policy_2d.state_marginal_.logpdf(pts)).sum() * (a[1] - a[0]) ** 2
        assert abs(mass - 1) < 2e-3


# --------------------------------------------------------------------------- §2–4 conditioning


def random_states(rng, n, radius=3.0):
    return rng.uniform(-radius, radius, (n, 2))


class TestConditioning:
    def test_conditional_density_is_joint_over_marginal(self, policy_2d):
        rng = np.random.default_rng(1)
        X = np.vstack([random_states(rng, 6), [[10.0, -7.0], [0.0, 0.0]]])
        cond = policy_2d.condition(X)
        U = rng.normal(0, 2, (9, 1))
        for b, x in enumerate(X):
            xi = np.hstack([np.repeat(x[None], len(U), 0), U])
            expected = policy_2d.predictive_.logpdf(xi) - policy_2d.state_marginal_.logpdf(x[None])
            assert_allclose(cond.as_student_t(b).logpdf(U), expected, rtol=1e-10, atol=1e-10)
            single = policy_2d.condition(x).as_student_t()
            assert_allclose(single.logpdf(U), expected, rtol=1e-10, atol=1e-10)

    def test_conditional_2d_action(self):
        # Dx = 1, Du = 2 from a synthetic joint t-mixture.
        rng = np.random.default_rng(2)
        K, D = 3, 3
        A = rng.standard_normal((K, D, D))
        scales = A @ np.swapaxes(A, 1, 2) + 0.2 * np.eye(D)
        joint = StudentTMixture([0.2, 0.3, 0.5], rng.standard_normal((K, D)), scales, [3.5, 6.0, 20.0])
        con = TMixtureConditioner(joint, 1)
        for x in [-2.0, 0.3, 4.0]:
            c = con.condition(np.array([x])).as_student_t()
            U = rng.standard_normal((5, 2))
            xi = np.hstack([np.full((5, 1), x), U])
            expected = joint.logpdf(xi) - joint.marginal([0]).logpdf([[x]])
            assert_allclose(c.logpdf(U), expected, rtol=1e-10, atol=1e-10)

    def test_batch_equals_single_state(self, policy_2d):
        rng = np.random.default_rng(3)
        X = random_states(rng, 5)
        batch = policy_2d.condition(X)
        assert batch.batched and batch.weights.shape == (5, policy_2d.predictive_.n_components)
        for b, x in enumerate(X):
            one = policy_2d.condition(x)
            assert not one.batched
            assert_allclose(batch.weights[b], one.weights, rtol=1e-13, atol=1e-300)
            assert_allclose(batch.means[b], one.means, rtol=1e-13)
            assert_allclose(batch.scales[b], one.scales, rtol=1e-13)
            for part in ("total", "aleatoric", "epistemic"):
                assert_allclose(
                    batch.moment_matched(part).covariances[b], one.moment_matched(part).covariances, rtol=1e-13
                )
            assert_allclose(policy_2d.predict(X)[b], policy_2d.predict(x), rtol=1e-13)

    def test_total_is_aleatoric_plus_epistemic(self, policy_2d):
        c = policy_2d.condition(random_states(np.random.default_rng(4), 10))
        assert_allclose(c.scales, c.aleatoric_scales + c.epistemic_scales, rtol=1e-12)

    def test_aleatoric_is_state_independent(self, policy_2d):
        c = policy_2d.condition(random_states(np.random.default_rng(5), 10, radius=50.0))
        al = c.aleatoric_scales
        assert_allclose(al, np.broadcast_to(al[0], al.shape), rtol=1e-14)

    def test_epistemic_vanishes_at_component_input_mean(self, policy_2d):
        m_in = policy_2d.predictive_.locations[:, :2]
        for k, x in enumerate(m_in):
            assert policy_2d.condition(x).epistemic_factor[k] < 1e-20

    @pytest.mark.parametrize("angle", np.linspace(0, 2 * np.pi, 6, endpoint=False))
    def test_epistemic_grows_along_rays(self, policy_2d, angle):
        d = np.array([np.cos(angle), np.sin(angle)])
        t = np.geomspace(2.0, 1e4, 40)
        c = policy_2d.condition(t[:, None] * d)
        assert np.all(np.diff(c.epistemic_factor, axis=0) > 0)  # every component, beyond the data
        inside = renyi2(policy_2d.condition(np.linspace(0, 1, 5)[:, None] * d).moment_matched("epistemic"))
        t_far = np.array([3.0, 10, 30, 100, 1e3, 1e4, 1e5])
        far = renyi2(policy_2d.condition(t_far[:, None] * d).moment_matched("epistemic"))
        assert np.all(np.diff(far) > 0) and far[0] > inside.max()
        # Far away the whole conditional scales with the distance: H2 grows by Du·log(10) per decade.
        assert abs((far[-1] - far[-2]) - np.log(10.0)) < 1e-2

    def test_predict_is_mean_of_samples(self, policy_2d):
        rng = np.random.default_rng(6)
        n = 20_000
        for x in [np.array([0.3, -0.4]), np.array([2.5, 2.0])]:
            draws = policy_2d.sample(np.repeat(x[None], n, 0), rng=rng)
            assert draws.shape == (n, 1)
            se = draws.std(axis=0) / np.sqrt(n)
            assert np.all(np.abs(draws.mean(axis=0) - policy_2d.predict(x)) < 5 * se)
            # And the sample variance matches the moment-matched total mixture.
            mm = policy_2d.condition(x).moment_matched("total")
            var = mixture_cov(mm.weights, mm.means, mm.covariances)[0, 0]
            c = (draws[:, 0] - draws[:, 0].mean()) ** 2
            assert abs(c.mean() - var) < 5 * c.std() / np.sqrt(n)
        assert policy_2d.sample(np.array([0.0, 0.0]), rng=0).shape == (1,)

    def test_moment_matched_factor_against_t_draws(self, policy_2d):
        x = np.array([1.5, -2.0])
        c = policy_2d.condition(x)
        n = 100_000
        for part, scales in (("total", c.scales), ("aleatoric", c.aleatoric_scales), ("epistemic", c.epistemic_scales)):
            mm = c.moment_matched(part)
            assert_allclose(mm.weights, c.weights)
            assert_allclose(mm.means, c.means)
            for k in range(c.n_components):
                draws = stats.multivariate_t(loc=c.means[k], shape=scales[k], df=c.dofs[k]).rvs(n, random_state=k)
                sq = (draws - c.means[k]) ** 2
                assert abs(sq.mean() - mm.covariances[k, 0, 0]) < 5 * sq.std() / np.sqrt(n) + 1e-8 * scales[k, 0, 0]


    def test_moment_matched_variance_equals_quadrature_at_low_dofs(self):
        """ν_c/(ν_c − 2), pinned: Var[u | x] by quadrature of p(x, u) (scipy's t pdfs) against the GMM's.

        Dofs ν' = 2.5 and 3 (ν_c = 3.5 and 4, factors 2.33 and 2): dropping the factor
        changes the variance by 35-50 %. Measured: |relative error| <= 4.2e-15; the quadrature
        is asked for rtol 1e-11, so the bound is 1e-9 (factor 100 on that).
        """
        from scipy import integrate

        w = np.array([0.4, 0.6])
        means = np.array([[0.0, 0.5], [1.0, -0.5]])
        S = np.array([[[1.0, 0.6], [0.6, 0.8]], [[0.5, -0.2], [-0.2, 0.4]]])
        nu = np.array([2.5, 3.0])
        con = TMixtureConditioner(StudentTMixture(w, means, S, nu), 1)
        comps = [stats.multivariate_t(loc=means[k], shape=S[k], df=nu[k]) for k in range(2)]

        def moment(x, power):
            f = lambda u: u**power * sum(w[k] * comps[k].pdf([x, u]) for k in range(2))  # noqa: E731
            return integrate.quad(f, -np.inf, np.inf, epsabs=0, epsrel=1e-11, limit=500)[0]

        for x in [-1.0, 0.4, 2.5]:
            z = moment(x, 0)
            mean = moment(x, 1) / z
            var = moment(x, 2) / z - mean**2
            mm = con.condition(np.array([x])).moment_matched("total")
            got = mixture_cov(mm.weights, mm.means, np.asarray(mm.covariances))[0, 0]
            assert abs(got / var - 1) < 1e-9, (x, got, var)

    def test_moment_matched_factor_on_a_low_dof_fit(self):
        """The same on a fitted policy with few data (ν_c = 14, factor 1.17: a 17 % effect).

        Monte Carlo of t draws with the conditional's scale and dof: measured error 0.23 SE
        (one SE = 0.36 % of the variance, 200k draws); bound 5 SE. Without the factor the
        error is 40 SE; asserted > 20 SE, so the test cannot pass without it.
        """
        rng = np.random.default_rng(0)
        X = rng.uniform(-1, 1, (10, 2))
        U = np.sin(2 * X[:, :1]) + 0.5 * X[:, 1:] + 0.1 * rng.standard_normal((10, 1))
        policy = BGMMPolicy(1, random_state=0).fit(X, U)
        c = policy.condition(np.array([0.7, -1.5]))
        assert c.dofs[0] < 15
        mm = c.moment_matched("total")
        n = 200_000
        draws = stats.multivariate_t(loc=c.means[0], shape=c.scales[0], df=c.dofs[0]).rvs(n, random_state=1)
        sq = (draws - c.means[0]) ** 2
        se = sq.std() / np.sqrt(n)
        assert abs(sq.mean() - mm.covariances[0, 0, 0]) < 5 * se
        assert abs(sq.mean() - c.scales[0, 0, 0]) > 20 * se  # without ν/(ν-2)


# --------------------------------------------------------------------------- Gaussian limit vs gmr


class TestGaussianLimitAgainstGmr:
    """With dofs of 1e7 the t-mixture conditional is Gaussian mixture regression (gmr)."""

    @pytest.fixture(scope="class")
    def setup(self):
        gmr = pytest.importorskip("gmr")
        rng = np.random.default_rng(7)
        K, Dx, Du = 3, 2, 2
        D = Dx + Du
        A = rng.standard_normal((K, D, D))
        cov = A @ np.swapaxes(A, 1, 2) / D + 0.3 * np.eye(D)
        means = 1.5 * rng.standard_normal((K, D))
        w = np.array([0.2, 0.5, 0.3])
        joint = StudentTMixture(w, means, cov, np.full(K, 1e7))
        ref = gmr.GMM(n_components=K, priors=w, means=means, covariances=cov)
        return TMixtureConditioner(joint, Dx), ref, rng

    def test_condition(self, setup):
        con, ref, rng = setup
        for x in rng.standard_normal((5, 2)) * 1.5:
            expected = ref.condition([0, 1], x)
            mm = con.condition(x).moment_matched("total")
            assert_allclose(mm.weights, expected.priors, rtol=1e-5, atol=1e-8)
            assert_allclose(mm.means, expected.means, rtol=1e-5, atol=1e-8)
            assert_allclose(mm.covariances, expected.covariances, rtol=1e-5, atol=1e-8)

    def test_predict(self, setup):
        con, ref, rng = setup
        X = rng.standard_normal((50, 2)) * 1.5
        assert_allclose(con.condition(X).mean(), ref.predict([0, 1], X), rtol=1e-5, atol=1e-8)

    def test_gaussian_mixture_condition_is_gmr_exactly(self, setup):
        con, ref, rng = setup
        from models import GaussianMixture

        g = GaussianMixture(ref.priors, ref.means, ref.covariances)
        for x in rng.standard_normal((3, 2)):
            expected = ref.condition([0, 1], x)
            got = g.condition([0, 1], x)
            assert_allclose(got.weights, expected.priors, rtol=1e-10)
            assert_allclose(got.means, expected.means, rtol=1e-10)
            assert_allclose(got.covariances, expected.covariances, rtol=1e-10)

"""The stabilising tracker and its product of experts with the BGMM policy (math.md §8)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from models import BGMMPolicy, LinearTracker, ProductOfExperts, StudentTMixture, TMixtureConditioner


def riccati_by_iteration(A, B, Q, R, iters=100_000, tol=1e-13):
    """Value iteration of the discrete Riccati recursion (independent of scipy's DARE solver)."""
    P = Q.copy()
    for _ in range(iters):
        M = R + B.T @ P @ B
        P_new = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(M, B.T @ P @ A)
        if np.max(np.abs(P_new - P)) < tol * max(1.0, np.max(np.abs(P))):
            return P_new
        P = P_new
    raise AssertionError("Riccati iteration did not converge")


@pytest.fixture(scope="module")
def policy_1d():
    """Dx = Du = 1: actions sin(3x) + noise 0.05 on x ∈ [-1, 1]."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 1))
    U = np.sin(3 * X) + 0.05 * rng.standard_normal((300, 1))
    return BGMMPolicy(6, random_state=0).fit(X, U)


@pytest.fixture(scope="module")
def conditioner_2d():
    """Dx = Du = 2 from a synthetic joint t-mixture (acts like a policy: it has ``condition``)."""
    rng = np.random.default_rng(1)
    K, D = 3, 4
    a = rng.standard_normal((K, D, D))
    scales = a @ np.swapaxes(a, 1, 2) / D + 0.2 * np.eye(D)
    joint = StudentTMixture([0.3, 0.3, 0.4], rng.standard_normal((K, D)), scales, [8.0, 15.0, 40.0])
    return TMixtureConditioner(joint, 2)


class TestLinearTracker:
    @pytest.mark.parametrize(
        "dt, q, r",
        [
            (0.1, 1.0, 1.0),
            (0.01, 10.0, 0.1),
            (0.5, np.diag([1.0, 2.0, 5.0]), np.array([[1.0, 0.2, 0], [0.2, 2.0, 0], [0, 0, 0.5]])),
        ],
    )
    def test_gain_solves_dare(self, dt, q, r):
        d = 3
        tr = LinearTracker(np.zeros(d), dt, q, r)
        A, B = np.eye(d), dt * np.eye(d)
        Q = q * np.eye(d) if np.ndim(q) == 0 else q
        R = r * np.eye(d) if np.ndim(r) == 0 else r
        P = riccati_by_iteration(A, B, Q, R)
        residual = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q
        assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(P))
        M = R + B.T @ P @ B
        assert_allclose(tr.gain, np.linalg.solve(M, B.T @ P @ A), rtol=1e-7, atol=1e-10)
        assert_allclose(tr.covariance, np.linalg.inv(M), rtol=1e-7, atol=1e-10)
        assert np.all(np.abs(np.linalg.eigvals(np.eye(d) - dt * tr.gain)) < 1)

    def test_rollout_reaches_goal(self):
        goal = np.array([0.4, -1.0])
        tr = LinearTracker(goal, 0.05, 1.0, 0.1)
        x = np.array([3.0, 2.0])
        for _ in range(500):
            x = x + 0.05 * tr.mean(x)
        assert_allclose(x, goal, atol=1e-6)
        assert_allclose(tr.predict(np.array([[0.4, -1.0]])), [[0.0, 0.0]], atol=1e-15)


def tracker_logpdf(tr, x, U):
    return stats.multivariate_normal(tr.mean(x), tr.covariance).logpdf(U)


class TestProductDensity:
    @pytest.mark.parametrize("part", ["total", "epistemic"])
    def test_1d_matches_normalised_product_on_grid(self, policy_1d, part):
        tr = LinearTracker([0.5], 0.1)
        poe = ProductOfExperts(policy_1d, tr, part=part)
        u = np.linspace(-30, 30, 60_001)
        wts = np.full_like(u, u[1] - u[0])
        wts[[0, -1]] /= 2
        for x in ([0.2], [-0.8], [3.0]):
            x = np.array(x)
            raw = np.exp(policy_1d.condition(x).moment_matched(part).logpdf(u[:, None]) + tracker_logpdf(tr, x, u))
            expected = raw / (raw @ wts)
            got = np.exp(poe.condition(x).logpdf(u[:, None]))
            assert np.max(np.abs(got - expected)) < 1e-7 * got.max()

    def test_2d_matches_normalised_product_on_grid(self, conditioner_2d):
        tr = LinearTracker([0.0, 0.5], 0.2, 1.0, 0.5)
        poe = ProductOfExperts(conditioner_2d, tr)
        a = np.linspace(-10, 10, 401)
        pts = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
        for x in (np.array([0.3, -0.2]), np.array([-1.5, 2.0])):
            raw = np.exp(conditioner_2d.condition(x).moment_matched().logpdf(pts) + tracker_logpdf(tr, x, pts))
            expected = raw / (raw.sum() * (a[1] - a[0]) ** 2)
            got = np.exp(poe.condition(x).logpdf(pts))
            assert np.max(np.abs(got - expected)) < 1e-5 * got.max()

    def test_batch_equals_single(self, conditioner_2d):
        tr = LinearTracker([0.0, 0.5], 0.2)
        poe = ProductOfExperts(conditioner_2d, tr)
        X = np.random.default_rng(2).normal(0, 2, (6, 2))
        batch = poe.condition(X)
        for b, x in enumerate(X):
            one = poe.condition(x)
            assert_allclose(batch.weights[b], one.weights, rtol=1e-12)
            assert_allclose(batch.means[b], one.means, rtol=1e-12)
            assert_allclose(batch.covariances[b], one.covariances, rtol=1e-12)
        assert_allclose(poe.predict(X), np.stack([poe.predict(x) for x in X]), rtol=1e-12)


class TestProductBehaviour:
    def test_far_from_data_follows_tracker(self, policy_1d):
        tr = LinearTracker([0.5], 0.1)
        poe = ProductOfExperts(policy_1d, tr)
        X = np.array([3.0, 10.0, 100.0, 1e3, 1e4])[:, None]
        bgmm, track, prod = policy_1d.predict(X), tr.mean(X), poe.predict(X)
        # Share of the way from the tracker's mean to the BGMM's that the product keeps.
        share = np.abs(prod - track)[:, 0] / np.abs(bgmm - track)[:, 0]
        assert np.all(np.diff(share) < 0)
        assert share[-2] < 0.01 and share[-1] < 1e-3

    def test_near_data_between_and_close_to_bgmm(self, policy_1d):
        tr = LinearTracker([0.5], 0.1)
        poe = ProductOfExperts(policy_1d, tr)
        X = np.linspace(-0.9, 0.9, 19)[:, None]
        dominated = policy_1d.condition(X).weights.max(axis=1) > 0.9  # one component: the product is a 1-D blend
        assert dominated.sum() >= 5
        bgmm, track, prod = (a[dominated, 0] for a in (policy_1d.predict(X), tr.mean(X), poe.predict(X)))
        assert np.all((prod - bgmm) * (prod - track) <= 0)  # between the two
        assert np.all(np.abs(prod - bgmm) < 0.1 * np.abs(track - bgmm))  # the confident BGMM dominates

    def test_sample_moments_match_predict(self, conditioner_2d):
        tr = LinearTracker([0.0, 0.5], 0.2)
        poe = ProductOfExperts(conditioner_2d, tr)
        x = np.array([0.5, -0.5])
        mean = poe.predict(x)
        mix = poe.condition(x)
        n = 100_000
        draws = mix.sample(n, rng=3)
        assert np.all(np.abs(draws.mean(0) - mean) < 5 * draws.std(0) / np.sqrt(n))
        cov = np.einsum("k,kij->ij", mix.weights, mix.covariances + np.einsum("ki,kj->kij", mix.means, mix.means))
        cov -= np.outer(mean, mean)
        c = draws - draws.mean(0)
        prod = np.einsum("ni,nj->nij", c, c)
        assert np.all(np.abs(prod.mean(0) - cov) < 5 * prod.std(0) / np.sqrt(n))
        # The PoE's own sampler, one draw per (repeated) state.
        m = 4_000
        own = poe.sample(np.repeat(x[None], m, 0), rng=4)
        assert own.shape == (m, 2)
        assert np.all(np.abs(own.mean(0) - mean) < 5 * own.std(0) / np.sqrt(m))
        assert poe.sample(x, rng=5).shape == (2,)


class TestCalibratedTracker:
    """Σ_s(x) = (a d² + b) I fitted to residuals; the product uses it state by state."""

    def test_recovers_the_variance_law(self):
        # residuals drawn with variance a d² + b around the tracker's mean: the fit recovers (a, b)
        rng = np.random.default_rng(3)
        base = LinearTracker([0.5, -0.2], 0.05)
        S = rng.uniform(-1, 1, (20_000, 2))
        d2 = np.sum((S - base.goal) ** 2, axis=1)
        a, b = 0.3, 0.01
        A = base.mean(S) + np.sqrt(a * d2 + b)[:, None] * rng.standard_normal(S.shape)
        from models import CalibratedTracker

        t = CalibratedTracker(base).fit(S, A)
        assert abs(t.slope_ - a) < 0.02 and abs(t.offset_ - b) < 0.005
        cov = t.covariance_at(S[:3])
        assert cov.shape == (3, 2, 2)
        assert_allclose(cov[:, 0, 0], t.slope_ * d2[:3] + t.offset_, rtol=1e-12)
        assert_allclose(cov[:, 0, 1], 0.0)
        assert t.covariance_at(S[0]).shape == (2, 2)

    def test_per_axis_fit_recovers_each_axis_law(self):
        """Residuals with variance ``a_j d² + b_j`` on axes of very different scales: the per-axis fit
        recovers each ``(a_j, b_j)``; the isotropic one is their mean on every axis."""
        rng = np.random.default_rng(5)
        base = LinearTracker([0.5, -0.2, 0.1], 0.05)
        S = rng.uniform(-1, 1, (40_000, 3))
        d2 = np.sum((S - base.goal) ** 2, axis=1)
        a, b = np.array([0.02, 0.05, 1.5]), np.array([0.001, 0.002, 0.05])
        A = base.mean(S) + np.sqrt(d2[:, None] * a + b) * rng.standard_normal(S.shape)
        from models import CalibratedTracker

        t = CalibratedTracker(base, axes="per-axis").fit(S, A)
        assert t.slope_.shape == (3,) and t.offset_.shape == (3,)
        assert_allclose(t.slope_, a, rtol=0.05)
        assert_allclose(t.offset_, b, atol=0.025)  # the intercepts: noisier where the slope is large
        cov = t.covariance_at(S[:4])
        assert cov.shape == (4, 3, 3)
        assert_allclose(np.diagonal(cov, axis1=1, axis2=2), d2[:4, None] * t.slope_ + t.offset_, rtol=1e-12)
        assert_allclose(cov - np.einsum("nii->ni", cov)[..., None] * np.eye(3), 0.0)  # diagonal
        iso = CalibratedTracker(base).fit(S, A)
        assert iso.slope_ == pytest.approx(np.mean(a), rel=0.05)
        floor = CalibratedTracker(base, anchor="floor", axes="per-axis").fit(S, A)
        assert np.all(floor.offset_ == 1e-4)
        from models.errors import InvalidInputError

        with pytest.raises(InvalidInputError, match="axes must be one of"):
            CalibratedTracker(base, axes="diagonal")

    def test_anchored_fit_measures_the_goal_variance_near_the_goal(self):
        """Residuals 0.01 within 0.1 of the goal, 1.0 at mid range, 0.0 far away (not monotone in d):
        the joint fit loses the goal (a clipped, b ≈ the mean); the anchored fit keeps b = 0.01."""
        from models import CalibratedTracker
        from models.errors import InvalidInputError

        base = LinearTracker([0.0], 0.05)
        S = np.r_[np.linspace(0.01, 0.1, 10), np.linspace(0.5, 1.0, 10), np.linspace(2.0, 3.0, 10)][:, None]
        r = np.r_[np.full(10, 0.01), np.full(10, 1.0), np.zeros(10)]
        A = base.mean(S) + np.sqrt(r)[:, None]  # per-axis squared residual r (D = 1)
        joint = CalibratedTracker(base).fit(S, A)
        assert joint.slope_ == 1e-6 and joint.offset_ > 0.3
        t = CalibratedTracker(base, anchor=1 / 3).fit(S, A)  # the 10 nearest pairs
        assert t.offset_ == pytest.approx(0.01)
        d2 = S[:, 0] ** 2
        assert t.slope_ == pytest.approx(max(np.sum((r - 0.01) * d2) / np.sum(d2 ** 2), 1e-6))
        for bad in (0.0, 1.0, np.nan, True, "ceiling"):
            with pytest.raises(InvalidInputError, match="anchor"):
                CalibratedTracker(base, anchor=bad)
        floor = CalibratedTracker(base, floor=1e-3, anchor="floor").fit(S, A)
        assert floor.offset_ == 1e-3
        assert floor.slope_ == pytest.approx(np.sum((r - 1e-3) * d2) / np.sum(d2 ** 2))
        assert_allclose(floor.covariance_at(S)[:, 0, 0], floor.slope_ * d2 + 1e-3, rtol=1e-12)

    def test_floor_anchored_product_settles_at_the_goal_by_simulation(self):
        """The docstring's claim, by integrating the product's flow: a teacher whose actions are biased by
        +0.05 at the goal x = 0 (the BGMM learns the bias); with the 10 %-anchored goal variance the
        product settles 0.03 off the goal (measured 0.033), with the floor within 0.005 (measured 0.0018)."""
        from models import CalibratedTracker

        rng = np.random.default_rng(0)
        S = rng.uniform(0.0, 1.0, (400, 1))
        A = -S + 0.05 + 0.05 * rng.standard_normal((400, 1))
        base = LinearTracker([0.0], 0.05)
        bgmm = BGMMPolicy(3, random_state=0).fit(S, A)
        assert bgmm.predict(np.zeros((1, 1)))[0, 0] == pytest.approx(0.05, abs=0.01)  # the bias is learned
        settled = {}
        for anchor in (0.1, "floor"):
            poe = ProductOfExperts(bgmm, CalibratedTracker(base, anchor=anchor).fit(S, A))
            x = np.array([[0.5]])
            for _ in range(2000):
                x = x + 0.05 * poe.predict(x)
            assert abs(poe.predict(x)[0, 0]) < 1e-8  # a fixed point
            settled[anchor] = abs(x[0, 0])
        assert settled["floor"] < 0.005 and settled[0.1] > 0.02

    def test_floor_and_errors(self):
        from models import CalibratedTracker
        from models.errors import InvalidInputError, NotFittedError

        base = LinearTracker([0.0, 0.0], 0.1)
        S = np.array([[0.1, 0.0], [0.2, 0.0], [0.3, 0.1]])
        t = CalibratedTracker(base, floor=1e-3).fit(S, base.mean(S))  # zero residuals
        assert t.offset_ == 1e-3 and t.slope_ == 1e-6
        with pytest.raises(NotFittedError, match="not fitted"):
            CalibratedTracker(base).covariance_at(S)
        with pytest.raises(InvalidInputError, match="at least 2"):
            CalibratedTracker(base).fit(S[:1], S[:1])
        with pytest.raises(InvalidInputError, match="floor"):
            CalibratedTracker(base, floor=0.0)
        with pytest.raises(InvalidInputError, match="LinearTracker"):
            CalibratedTracker("tracker")

    def test_product_uses_the_state_covariance(self, policy_1d):
        # batched PoE mean equals, state by state, the product with the constant Σ_s(x_i)
        from models import CalibratedTracker

        rng = np.random.default_rng(4)
        X = rng.uniform(-1, 1, (40, 1))
        U = np.sin(3 * X)
        t = CalibratedTracker(LinearTracker([0.0], 0.05)).fit(X, U)
        got = ProductOfExperts(policy_1d, t).predict(X)
        for i in range(len(X)):
            mix = policy_1d.condition(X[i]).moment_matched("total")
            want = mix.product(t.mean(X[i]), t.covariance_at(X[i])).mean()
            assert_allclose(got[i], want, rtol=1e-10, atol=1e-12)
        # and the variance grows with the distance: near the goal the tracker's mean dominates more
        near, far = np.array([[0.01]]), np.array([[0.9]])
        assert t.covariance_at(near)[0, 0, 0] < t.covariance_at(far)[0, 0, 0]

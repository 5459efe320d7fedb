"""Quadratic Rényi entropy (math.md §5, §5b) against Monte Carlo, grids and the dense pairwise form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models import (
    GaussianMixture,
    PairwiseEigen,
    ScaledCovariances,
    StudentTMixture,
    TMixtureConditioner,
    renyi2,
    renyi2_pairwise,
)


def random_gmm(rng, k, d, spread=1.5):
    a = rng.standard_normal((k, d, d))
    cov = a @ np.swapaxes(a, 1, 2) / d + 0.2 * np.eye(d)
    return GaussianMixture(rng.dirichlet(np.full(k, 2.0)), spread * rng.standard_normal((k, d)), cov)


def random_conditioner(rng, k=5, dx=3, du=2):
    d = dx + du
    a = rng.standard_normal((k, d, d))
    scales = a @ np.swapaxes(a, 1, 2) / d + 0.1 * np.eye(d)
    joint = StudentTMixture(rng.dirichlet(np.ones(k)), 2 * rng.standard_normal((k, d)), scales, rng.uniform(2.5, 30, k))
    return TMixtureConditioner(joint, dx)


class TestAgainstMonteCarlo:
    @pytest.mark.parametrize("d", [1, 2, 5])
    def test_renyi2_is_minus_log_expected_density(self, d):
        """H2 = -log ∫p² = -log E_p[p(u)]."""
        rng = np.random.default_rng(d)
        g = random_gmm(rng, 4, d)
        n = 100_000
        u = g.sample(n, rng=rng)
        p = np.exp(g.logpdf(u))
        mc, se = p.mean(), p.std() / np.sqrt(n)
        h2 = renyi2(g)
        assert isinstance(h2, float)
        assert abs(h2 + np.log(mc)) < 5 * se / mc  # delta method: se(log m) = se/m

    @pytest.mark.parametrize("d", [1, 2, 5])
    def test_below_shannon_entropy(self, d):
        rng = np.random.default_rng(10 + d)
        g = random_gmm(rng, 3, d)
        n = 100_000
        logp = g.logpdf(g.sample(n, rng=rng))
        h1, se = -logp.mean(), logp.std() / np.sqrt(n)
        assert renyi2(g) < h1 - 5 * se

    def test_single_gaussian_closed_form(self):
        # H2(N(μ, Σ)) = (D/2) log(4π) + ½ log|Σ|.
        cov = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
        g = GaussianMixture([1.0], [[1.0, -2.0, 3.0]], cov[None])
        assert_allclose(renyi2(g), 1.5 * np.log(4 * np.pi) + 0.5 * np.linalg.slogdet(cov)[1], rtol=1e-12)

    def test_integral_of_square_on_grid_1d(self):
        g = random_gmm(np.random.default_rng(20), 5, 1, spread=3.0)
        u = np.linspace(-25, 25, 50_001)
        p2 = np.exp(2 * g.logpdf(u[:, None]))
        integral = np.sum(p2[1:] + p2[:-1]) / 2 * (u[1] - u[0])
        assert_allclose(renyi2(g), -np.log(integral), rtol=1e-9)


class TestStructuredFastPath:
    def test_pairwise_eigen_identities(self):
        # math.md §5b, checked directly against dense linear algebra.
        rng = np.random.default_rng(30)
        a = rng.standard_normal((3, 4, 4))
        bases = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
        pe = PairwiseEigen.from_bases(bases)
        assert len(pe.i) == 6
        d = rng.standard_normal(4)
        for p, (i, j) in enumerate(zip(pe.i, pe.j)):
            assert_allclose(pe.eigvecs[p].T @ bases[i] @ pe.eigvecs[p], np.eye(4), atol=1e-10)
            for s_i, s_j in [(1.0, 1.0), (0.3, 7.0), (1e-6, 2.0)]:
                m = s_i * bases[i] + s_j * bases[j]
                denom = s_i + s_j * pe.eigvals[p]
                assert_allclose(pe.logdet_i[p] + np.log(denom).sum(), np.linalg.slogdet(m)[1], rtol=1e-10)
                assert_allclose(np.sum((pe.eigvecs[p].T @ d) ** 2 / denom), d @ np.linalg.solve(m, d), rtol=1e-8)

    @pytest.mark.parametrize("part", ["total", "aleatoric", "epistemic"])
    def test_conditional_fast_path_equals_pairwise(self, part):
        rng = np.random.default_rng(31)
        con = random_conditioner(rng)
        X = rng.normal(0, 3, (50, 3))
        mm = con.condition(X).moment_matched(part)
        assert isinstance(mm.structure, ScaledCovariances) and isinstance(mm.structure.pairs, PairwiseEigen)
        fast = renyi2(mm)
        assert fast.shape == (50,)
        assert_allclose(fast, renyi2_pairwise(mm), rtol=1e-12, atol=1e-10)

    @settings(max_examples=30, deadline=None, database=None)
    @given(
        seed=st.integers(0, 2**32 - 1),
        k=st.integers(1, 6),
        dx=st.integers(1, 4),
        du=st.integers(1, 4),
        radius=st.sampled_from([0.1, 3.0, 1e3]),
        part=st.sampled_from(["total", "aleatoric", "epistemic"]),
    )
    def test_fast_path_equals_pairwise_property(self, seed, k, dx, du, radius, part):
        rng = np.random.default_rng(seed)
        con = random_conditioner(rng, k=k, dx=dx, du=du)
        mm = con.condition(rng.normal(0, radius, (7, dx))).moment_matched(part)
        assert_allclose(renyi2(mm), renyi2_pairwise(mm), rtol=1e-10, atol=1e-9)

    def test_policy_fast_path_equals_pairwise(self, policy_2d):
        X = np.random.default_rng(32).uniform(-4, 4, (30, 2))
        for part in ("total", "epistemic"):
            mm = policy_2d.condition(X).moment_matched(part)
            assert_allclose(renyi2(mm), renyi2_pairwise(mm), rtol=1e-12, atol=1e-10)

    def test_well_separated_components_along_a_path(self):
        # Far-apart, narrow components: along a path most pairs are negligible in whole blocks of
        # states (the fast path skips them); the result must still equal the full pairwise sum.
        rng = np.random.default_rng(35)
        k, dx, du = 8, 2, 3
        d = dx + du
        a = rng.standard_normal((k, d, d)) * 0.1
        scales = a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(d)
        joint = StudentTMixture(rng.dirichlet(np.ones(k)), 20.0 * rng.standard_normal((k, d)), scales, np.full(k, 40.0))
        con = TMixtureConditioner(joint, dx)
        t = np.linspace(0.0, 1.0, 500)[:, None]
        X = con.m_in[0] + t * (con.m_in[1] - con.m_in[0])
        for part in ("total", "epistemic"):
            mm = con.condition(X).moment_matched(part)
            assert_allclose(renyi2(mm), renyi2_pairwise(mm), rtol=1e-12, atol=1e-11)

    def test_batched_equals_per_element(self):
        rng = np.random.default_rng(33)
        con = random_conditioner(rng)
        X = rng.normal(0, 2, (8, 3))
        mm = con.condition(X).moment_matched("epistemic")
        batched = renyi2(mm)
        for b in range(8):
            single = con.condition(X[b]).moment_matched("epistemic")
            assert_allclose(batched[b], renyi2(single), rtol=1e-13)
            assert_allclose(batched[b], renyi2(mm[b]), rtol=1e-13)
            dense = GaussianMixture(mm.weights[b], mm.means[b], mm.covariances[b])  # no structure
            assert dense.structure is None
            assert_allclose(batched[b], renyi2(dense), rtol=1e-11)

    def test_batched_dense_equals_per_element(self):
        rng = np.random.default_rng(34)
        gs = [random_gmm(rng, 3, 2) for _ in range(4)]
        batch = GaussianMixture(
            np.stack([g.weights for g in gs]), np.stack([g.means for g in gs]), np.stack([g.covariances for g in gs])
        )
        assert_allclose(renyi2(batch), [renyi2(g) for g in gs], rtol=1e-13)
        assert_allclose(renyi2(batch), renyi2_pairwise(batch), rtol=1e-13)


class TestStability:
    def test_far_apart_components_and_tiny_weights(self):
        # Cross terms underflow to exp(-1e16); H2 is then -log Σ_k w_k² N(0 | 0, 2Σ_k).
        w = np.array([1.0 - 2e-200, 1e-200, 1e-200])
        m = np.array([[0.0, 0.0], [1e8, 0.0], [0.0, -1e8]])
        cov = np.stack([np.eye(2), 1e-6 * np.eye(2), 1e4 * np.eye(2)])
        g = GaussianMixture(w, m, cov)
        h = renyi2(g)
        assert np.isfinite(h)
        expected = -np.log(np.sum(w**2 / (4 * np.pi * np.array([1.0, 1e-6, 1e4]))))
        assert_allclose(h, expected, rtol=1e-12)
        assert_allclose(renyi2_pairwise(g), expected, rtol=1e-12)

    def test_zero_weight_component(self):
        g = GaussianMixture([0.0, 1.0], [[0.0], [3.0]], [[[1.0]], [[2.0]]])
        assert_allclose(renyi2(g), 0.5 * np.log(4 * np.pi * 2.0), rtol=1e-12)

    def test_huge_weight_and_distance_only_in_far_states(self):
        con = random_conditioner(np.random.default_rng(40))
        X = np.array([[1e6, -1e6, 1e6], [1e9, 0.0, 0.0], [0.0, 0.0, 0.0]])
        for part in ("total", "aleatoric", "epistemic"):
            mm = con.condition(X).moment_matched(part)
            h = renyi2(mm)
            assert np.all(np.isfinite(h))
            assert_allclose(h, renyi2_pairwise(mm), rtol=1e-10)

    @pytest.mark.parametrize("magnitude", [1e-60, 1e-30, 1.0, 1e30, 1e60])
    def test_structured_scales_beyond_the_float_range_of_a_determinant(self, magnitude):
        # (s_i + s_j λ)^D over/underflows for these scales; H2 must not.
        rng = np.random.default_rng(42)
        k, d, n = 4, 7, 5
        a = rng.standard_normal((k, d, d))
        bases = a @ np.swapaxes(a, 1, 2) / d + 0.1 * np.eye(d)
        pairs = PairwiseEigen.from_bases(bases)
        scales = magnitude * rng.uniform(0.5, 2.0, (n, k))
        scales[0, 0] = 1.0  # mix ordinary and extreme scales in one state
        means = np.sqrt(magnitude) * rng.standard_normal((n, k, d))
        w = rng.dirichlet(np.ones(k), size=n)
        g = GaussianMixture(w, means, ScaledCovariances(bases, scales, pairs))
        dense = GaussianMixture(w, means, scales[..., None, None] * bases)
        h = renyi2(g)
        assert np.all(np.isfinite(h))
        assert_allclose(h, renyi2(dense), rtol=1e-10, atol=1e-9)

    def test_single_component_conditioner(self):
        rng = np.random.default_rng(43)
        a = rng.standard_normal((1, 4, 4))
        joint = StudentTMixture([1.0], rng.standard_normal((1, 4)), a @ np.swapaxes(a, 1, 2) + np.eye(4), [6.0])
        mm = TMixtureConditioner(joint, 2).condition(rng.standard_normal((3, 2))).moment_matched("total")
        # One Gaussian: H2 = (D/2) log(4π) + ½ log|Σ|.
        expected = [np.log(4 * np.pi) + 0.5 * np.linalg.slogdet(c[0])[1] for c in mm.covariances]
        assert_allclose(renyi2(mm), expected, rtol=1e-12)

    def test_epistemic_at_component_mean_is_finite(self):
        con = random_conditioner(np.random.default_rng(41))
        # At x = m^i_k component k's epistemic scale is only the jitter: very narrow but finite.
        h = renyi2(con.condition(con.m_in).moment_matched("epistemic"))
        assert np.all(np.isfinite(h))

"""Bad input to ``models`` raises typed errors (``ValueError`` subclasses) naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from models import (
    ActiveBGMMError,
    BGMMPolicy,
    GaussianMixture,
    InvalidInputError,
    LinearTracker,
    NotFittedError,
    ProductOfExperts,
    StudentTMixture,
    TMixtureConditioner,
    renyi2,
)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    return rng.uniform(-1, 1, (60, 2)), rng.standard_normal((60, 1))


def test_hierarchy():
    assert issubclass(InvalidInputError, ValueError) and issubclass(InvalidInputError, ActiveBGMMError)
    assert issubclass(NotFittedError, ValueError) and issubclass(NotFittedError, ActiveBGMMError)


class TestFitInput:
    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_states(self, data, bad):
        X, U = data[0].copy(), data[1]
        X[3, 1] = bad
        with pytest.raises(InvalidInputError, match="states contains NaN or infinity"):
            BGMMPolicy(2).fit(X, U)

    @pytest.mark.parametrize("bad", [np.nan, np.inf])
    def test_non_finite_actions(self, data, bad):
        X, U = data[0], data[1].copy()
        U[0, 0] = bad
        with pytest.raises(InvalidInputError, match="actions contains NaN or infinity"):
            BGMMPolicy(2).fit(X, U)

    def test_row_counts_differ(self, data):
        with pytest.raises(InvalidInputError, match="same number of rows, got 60 and 59"):
            BGMMPolicy(2).fit(data[0], data[1][:-1])

    def test_1d_states(self, data):
        with pytest.raises(InvalidInputError, match=r"states must be 2-D .*a\[:, None\]"):
            BGMMPolicy(2).fit(data[0][:, 0], data[1])

    def test_1d_actions(self, data):
        with pytest.raises(InvalidInputError, match="actions must be 2-D"):
            BGMMPolicy(2).fit(data[0], data[1][:, 0])

    def test_non_numeric(self, data):
        with pytest.raises(InvalidInputError, match="states must be numeric"):
            BGMMPolicy(2).fit([["a", "b"]] * 60, data[1])

    def test_fewer_samples_than_components(self, data):
        with pytest.raises(InvalidInputError, match="too few samples: 5 samples for n_components=10"):
            BGMMPolicy(10).fit(data[0][:5], data[1][:5])

    @pytest.mark.parametrize("k", [0, -1, 2.5])
    def test_bad_n_components(self, data, k):
        with pytest.raises(InvalidInputError, match="n_components must be a positive integer"):
            BGMMPolicy(k).fit(*data)


class TestNotFitted:
    @pytest.mark.parametrize(
        "call",
        [
            lambda p: p.condition(np.zeros(2)),
            lambda p: p.predict(np.zeros((1, 2))),
            lambda p: p.sample(np.zeros((1, 2))),
            lambda p: p.state_marginal_,
            lambda p: p.conditioner_,
        ],
    )
    def test_use_before_fit(self, call):
        with pytest.raises(NotFittedError, match="not fitted yet"):
            call(BGMMPolicy(2))


class TestFittedPolicyInput:
    @pytest.fixture(scope="class")
    def policy(self, data):
        return BGMMPolicy(2, random_state=0).fit(*data)

    @pytest.mark.parametrize("x", [np.zeros(3), np.zeros((4, 1)), np.zeros((2, 2, 2)), np.zeros(())])
    def test_wrong_state_dimension(self, policy, x):
        with pytest.raises(InvalidInputError, match=r"x must have shape \(2,\) or \(N, 2\)"):
            policy.condition(x)
        with pytest.raises(InvalidInputError, match=r"x must have shape \(2,\) or \(N, 2\)"):
            policy.predict(x)
        with pytest.raises(InvalidInputError, match=r"x must have shape \(2,\) or \(N, 2\)"):
            policy.sample(x)

    def test_nan_state(self, policy):
        with pytest.raises(InvalidInputError, match="x contains NaN or infinity"):
            policy.condition([0.0, np.nan])

    def test_invalid_part(self, policy):
        msg = r"part must be one of \('total', 'aleatoric', 'epistemic'\), got 'noise'"
        with pytest.raises(InvalidInputError, match=msg):
            policy.condition(np.zeros(2)).moment_matched("noise")

    def test_batched_as_student_t_needs_index(self, policy):
        with pytest.raises(InvalidInputError, match="needs the batch index b"):
            policy.condition(np.zeros((3, 2))).as_student_t()

    def test_poe_part_and_dimension(self, policy):
        with pytest.raises(InvalidInputError, match="part must be one of"):
            ProductOfExperts(policy, LinearTracker([0.0], 0.1), part="bogus")
        with pytest.raises(InvalidInputError, match="the tracker acts in 2 dimensions, the policy in 1"):
            ProductOfExperts(policy, LinearTracker([0.0, 0.0], 0.1)).condition(np.zeros(2))


class TestGaussianMixtureInput:
    def test_not_spd(self):
        with pytest.raises(InvalidInputError, match="covariances must be symmetric positive definite"):
            GaussianMixture([1.0], [[0.0, 0.0]], [[[1.0, 2.0], [2.0, 1.0]]])

    def test_not_symmetric(self):
        with pytest.raises(InvalidInputError, match="covariances must be symmetric"):
            GaussianMixture([1.0], [[0.0, 0.0]], [[[1.0, 0.5], [0.0, 1.0]]])

    def test_weights_not_summing_to_one(self):
        with pytest.raises(InvalidInputError, match="weights must sum to 1"):
            GaussianMixture([0.5, 0.6], [[0.0], [1.0]], np.ones((2, 1, 1)))

    def test_negative_weights(self):
        with pytest.raises(InvalidInputError, match="weights must be non-negative"):
            GaussianMixture([1.5, -0.5], [[0.0], [1.0]], np.ones((2, 1, 1)))

    def test_shapes(self):
        with pytest.raises(InvalidInputError, match="means must have shape"):
            GaussianMixture([0.5, 0.5], [[0.0]], np.ones((2, 1, 1)))
        with pytest.raises(InvalidInputError, match="covariances must have shape"):
            GaussianMixture([0.5, 0.5], [[0.0], [1.0]], np.ones((2, 2, 2)))
        with pytest.raises(InvalidInputError, match=r"weights must be \(K,\) or \(B, K\)"):
            GaussianMixture(np.full((1, 1, 1), 1.0), np.zeros((1, 1, 1, 1)), np.ones((1, 1, 1, 1, 1)))

    def test_nan_means(self):
        with pytest.raises(InvalidInputError, match="means contains NaN or infinity"):
            GaussianMixture([1.0], [[np.nan]], [[[1.0]]])

    def test_logpdf_input(self):
        g = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
        with pytest.raises(InvalidInputError, match="X must be 2-D"):
            g.logpdf(np.zeros(2))
        with pytest.raises(InvalidInputError, match="X must have 2 columns, got 3"):
            g.logpdf(np.zeros((1, 3)))

    def test_condition_values_shape(self):
        g = GaussianMixture([1.0], [[0.0, 0.0, 0.0]], [np.eye(3)])
        with pytest.raises(InvalidInputError, match=r"values must have shape \(2,\)"):
            g.condition([0, 1], [1.0])

    def test_product_dimension(self):
        g = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
        with pytest.raises(InvalidInputError, match="the Gaussian expert must have dimension 2"):
            g.product(np.zeros(3), np.eye(3))

    def test_batched_needs_index(self):
        g = GaussianMixture(np.ones((2, 1)), np.zeros((2, 1, 1)), np.ones((2, 1, 1, 1)))
        with pytest.raises(InvalidInputError, match="needs an unbatched mixture"):
            g.sample(3)
        with pytest.raises(InvalidInputError, match="needs an unbatched mixture"):
            g.condition([0], [0.0])

    def test_renyi2_needs_gaussian_mixture(self):
        t = StudentTMixture([1.0], [[0.0]], [[[1.0]]], [5.0])
        with pytest.raises(InvalidInputError, match="renyi2 needs a GaussianMixture, got StudentTMixture"):
            renyi2(t)


class TestStudentTInput:
    def test_inconsistent_shapes(self):
        with pytest.raises(InvalidInputError, match="inconsistent shapes"):
            StudentTMixture([1.0], [[0.0, 0.0]], [[[1.0]]], [5.0])

    def test_dofs_and_weights(self):
        with pytest.raises(InvalidInputError, match="dofs must be positive"):
            StudentTMixture([1.0], [[0.0]], [[[1.0]]], [0.0])
        with pytest.raises(InvalidInputError, match="weights must be non-negative and sum to 1"):
            StudentTMixture([0.7], [[0.0]], [[[1.0]]], [5.0])

    def test_not_spd_scales(self):
        with pytest.raises(InvalidInputError, match="scales must be symmetric positive definite"):
            StudentTMixture([1.0], [[0.0]], [[[-1.0]]], [5.0])

    def test_rank(self):
        with pytest.raises(InvalidInputError, match=r"locations must be 2-D"):
            StudentTMixture([1.0], [0.0], [[[1.0]]], [5.0])

    def test_moment_matching_needs_dof_above_two(self):
        with pytest.raises(InvalidInputError, match="moment matching needs every dof > 2"):
            StudentTMixture([1.0], [[0.0]], [[[1.0]]], [2.0]).moment_matched()

    def test_conditioner(self):
        t = StudentTMixture([1.0], [[0.0, 0.0]], [np.eye(2)], [5.0])
        for n_in in (0, 2):
            with pytest.raises(InvalidInputError, match="n_inputs must be in 1..1"):
                TMixtureConditioner(t, n_in)
        low = StudentTMixture([1.0], [[0.0, 0.0]], [np.eye(2)], [0.5])
        with pytest.raises(InvalidInputError, match="conditional dofs"):
            TMixtureConditioner(low, 1)


class TestTrackerInput:
    @pytest.mark.parametrize("dt", [0.0, -0.1, np.nan])
    def test_dt(self, dt):
        with pytest.raises(InvalidInputError, match="dt must be positive"):
            LinearTracker([0.0], dt)

    def test_weights_shape(self):
        with pytest.raises(InvalidInputError, match=r"must be scalars or \(2, 2\) matrices"):
            LinearTracker([0.0, 0.0], 0.1, np.eye(3))

    def test_goal_and_state(self):
        with pytest.raises(InvalidInputError, match="goal contains NaN"):
            LinearTracker([np.nan], 0.1)
        with pytest.raises(InvalidInputError, match="x must have 2 columns"):
            LinearTracker([0.0, 0.0], 0.1).mean(np.zeros((1, 3)))


def test_condition_far_beyond_double_precision_is_a_clear_error(data):
    X, U = data
    policy = BGMMPolicy(3, random_state=0).fit(X, U)
    assert np.all(np.isfinite(policy.predict(np.array([[1e10, -1e10]]))))  # far, but representable
    with pytest.raises(InvalidInputError, match=r"so far from the data that the conditional overflows"):
        policy.predict(np.array([[1e300, 0.0]]))
    with pytest.raises(InvalidInputError, match=r"x = \[0.0, 1e\+300\]"):
        policy.condition(np.array([[0.0, 0.0], [0.0, 1e300]]))  # the offending row is named


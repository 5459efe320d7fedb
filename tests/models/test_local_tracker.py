"""goal-anchored-local's tracker (docs/math.md §8): its covariance against a loop over components, its limits."""

from __future__ import annotations

import numpy as np
import pytest

from models import BGMMPolicy
from models.errors import InvalidInputError
from models.local_tracker import LocalTracker
from models.poe import CalibratedTracker, LinearTracker


@pytest.fixture
def fitted():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 60)
    S = np.vstack([np.stack([1 - t, 0.5 * np.sin(3 * t) + s], 1) for s in (0.0, 0.1)]) + 0.01 * rng.normal(size=(120, 2))
    A = np.gradient(S, axis=0) / 0.05
    policy = BGMMPolicy(6, random_state=0).fit(S, A)
    inner = CalibratedTracker(LinearTracker([0.0, 0.0], 0.05), anchor="floor").fit(S, A)
    return policy, inner, S


def test_covariance_is_the_inner_one_inflated_by_the_nearest_components_gaussian_weight(fitted):
    policy, inner, S = fitted
    local = LocalTracker.of_policy(inner, policy, 15.0)
    pred = policy.predictive_
    X = np.vstack([S[::7], np.random.default_rng(1).uniform(-2, 3, size=(30, 2))])
    for x in X:  # a loop over components, the scales inverted one by one
        m2 = min(float((x - pred.locations[k, :2]) @ np.linalg.solve(pred.scales[k, :2, :2], x - pred.locations[k, :2]))
                 for k in range(pred.n_components))
        want = (1 + 15.0 * np.exp(-0.5 * m2)) * inner.covariance_at(x)
        assert np.allclose(local.covariance_at(x), want, rtol=1e-12, atol=0)
    batch = local.covariance_at(X)
    assert batch.shape == (len(X), 2, 2)
    assert np.allclose(batch, [local.covariance_at(x) for x in X], rtol=1e-14)
    assert np.array_equal(local.mean(X), inner.mean(X))


def test_nearness_is_one_at_a_component_and_vanishes_far_from_the_data(fitted):
    policy, inner, _ = fitted
    local = LocalTracker.of_policy(inner, policy, 15.0)
    assert local.nearness(policy.predictive_.locations[0, :2]) == pytest.approx(1.0, abs=1e-12)
    far = np.array([50.0, -50.0])
    assert local.nearness(far) < 1e-12
    assert np.allclose(local.covariance_at(far), inner.covariance_at(far), rtol=1e-10)
    assert np.allclose(LocalTracker.of_policy(inner, policy, 0.0).covariance_at(far), inner.covariance_at(far))


def test_bad_arguments_are_named(fitted):
    policy, inner, _ = fitted
    pred = policy.predictive_
    with pytest.raises(InvalidInputError, match="CalibratedTracker"):
        LocalTracker(inner.tracker, pred.locations[:, :2], pred.scales[:, :2, :2], 1.0)
    with pytest.raises(InvalidInputError, match="inflation"):
        LocalTracker(inner, pred.locations[:, :2], pred.scales[:, :2, :2], -1.0)
    with pytest.raises(InvalidInputError, match="do not fit"):
        LocalTracker(inner, pred.locations, pred.scales, 1.0)

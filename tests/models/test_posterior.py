"""A fitted BGMM's variational posterior written to JSON and read back warm-starts the same refit, bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from models import BGMMPolicy, VariationalPosterior
from models.errors import InvalidInputError
from models.posterior import data_digest


def _data(seed=0, n=150):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, size=(n, 2))
    return x, np.c_[-x[:, 0], np.sin(3 * x[:, 1])] + 0.05 * rng.normal(size=x.shape)


@pytest.mark.parametrize("prior", ["dirichlet_process", "dirichlet_distribution"])
def test_a_posterior_through_json_warm_starts_the_same_refit_as_the_policy_itself(prior):
    X, U = _data()
    first = BGMMPolicy(6, random_state=0, weight_concentration_prior_type=prior).fit(X[:100], U[:100])
    post = VariationalPosterior.from_dict(json.loads(json.dumps(VariationalPosterior.of(first).to_dict())))
    assert post.n_components == 6 and (post.n_states, post.n_actions) == (2, 2)
    a = BGMMPolicy(6, random_state=0, weight_concentration_prior_type=prior).fit(X, U, init=first)
    b = BGMMPolicy(6, random_state=0, weight_concentration_prior_type=prior).fit(X, U, init=post)
    grid = np.random.default_rng(1).uniform(-1, 1, size=(40, 2))
    np.testing.assert_array_equal(a.predict(grid), b.predict(grid))
    assert a.bgmm_.n_iter_ == b.bgmm_.n_iter_ and a.bgmm_.lower_bound_ == b.bgmm_.lower_bound_
    # the posterior is a copy: refitting from it leaves it, and the policy it came from, unchanged
    np.testing.assert_array_equal(post.arrays["means_"], first.bgmm_.means_)


def test_a_bad_posterior_is_refused_by_name():
    X, U = _data()
    good = VariationalPosterior.of(BGMMPolicy(4, random_state=0).fit(X, U)).to_dict()
    for change, match in (({"means_": "x"}, "means_ is not an array of numbers"),
                          ({"covariances_": np.zeros((4, 3, 3)).tolist()}, r"covariances_ has shape \(4, 3, 3\)"),
                          ({"degrees_of_freedom_": [1.0, float("nan"), 1.0, 1.0]}, "degrees_of_freedom_ holds a non-finite"),
                          ({"n_states": 0}, "n_states must be an integer >= 1"),
                          ({"weight_concentration_type": "uniform"}, "unknown weight_concentration_type"),
                          ({"weight_concentration": [[1.0] * 4]}, "two arrays"),
                          ({"lower_bound": "high"}, "lower_bound must be a finite number")):
        with pytest.raises(InvalidInputError, match=match):
            VariationalPosterior.from_dict(good | change)
    with pytest.raises(InvalidInputError, match="missing field"):
        VariationalPosterior.from_dict({k: v for k, v in good.items() if k != "means_"})
    with pytest.raises(InvalidInputError, match="mapping"):
        VariationalPosterior.from_dict([1, 2])
    with pytest.raises(InvalidInputError, match="fitted BGMMPolicy"):
        VariationalPosterior.of(BGMMPolicy(4))
    post = VariationalPosterior.from_dict(good)
    with pytest.raises(InvalidInputError, match="init has 4 components"):
        BGMMPolicy(5).fit(X, U, init=post)


def test_the_data_digest_tells_the_same_data_from_any_change():
    X, U = _data()
    d = data_digest(X, U)
    assert d == data_digest(X.copy(), U.copy())
    Y = X.copy()
    Y[3, 1] = np.nextafter(Y[3, 1], 2.0)  # one bit
    assert data_digest(Y, U) != d and data_digest(X[:-1], U[:-1]) != d and data_digest(U, X) != d

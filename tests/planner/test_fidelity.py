"""The fidelity monitor: the path distance by hand and by brute force, and the stopping rule that needs it."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InvalidInputError
from planner.fidelity import path_distance, reproduction_errors
from planner.loop import ActiveLearner
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task


def test_path_distance_by_hand():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert path_distance(a, a) == 0.0
    # a path stuck at the start: it is 0 from its nearest point; the reference's far end misses it by 1
    assert path_distance(a[:1], a) == pytest.approx(0.5 * (0.0 + 0.5))
    # a parallel offset by 0.3 is 0.3 from the reference everywhere
    assert path_distance(a + [0.0, 0.3], a) == pytest.approx(0.3)
    assert path_distance(a, a[::-1]) == 0.0  # a set distance: direction does not count


def test_path_distance_matches_a_loop_and_is_symmetric():
    rng = np.random.default_rng(3)
    p, r = rng.normal(size=(17, 3)), rng.normal(size=(9, 3))
    one = np.mean([min(np.linalg.norm(x - y) for y in r) for x in p])
    two = np.mean([min(np.linalg.norm(x - y) for x in p) for y in r])
    assert path_distance(p, r) == pytest.approx(0.5 * (one + two), rel=1e-12)
    assert path_distance(p, r) == pytest.approx(path_distance(r, p), rel=1e-12)


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.zeros((3, 3)), np.array([[np.nan, 0.0]])])
def test_path_distance_refuses_bad_paths(bad):
    with pytest.raises(InvalidInputError, match="path_distance"):
        path_distance(bad, np.zeros((2, 2)))


@pytest.fixture(scope="module")
def learner():
    return ActiveLearner(Point2DWorld(load_task("reach2d")), strategy="random", n_components=8, q_components=3,
                         stop_at=0.01, monitor_starts=20)


def test_reproduction_error_is_the_mean_over_the_demonstrations(learner):
    errors = reproduction_errors(learner.model, learner.poe, [d.start for d in learner.demonstrations],
                                 [d.states for d in learner.demonstrations])
    assert errors.shape == (len(learner.demonstrations),) and np.all(errors >= 0)
    assert learner.reproduction_error() == pytest.approx(errors.mean(), rel=1e-12)
    with pytest.raises(InvalidInputError, match="starts for"):
        reproduction_errors(learner.model, learner.poe, np.zeros((1, 2)), [])


def test_the_stopping_rule_needs_the_demonstrations_reproduced(learner):
    monitor = learner.predicted_success()
    assert monitor >= learner.stop_at
    error = learner.reproduction_error()
    learner.max_reproduction_error = 0.5 * error
    assert not learner.would_stop(monitor)  # success alone does not end teaching
    learner.max_reproduction_error = 2.0 * error
    assert learner.would_stop(monitor)
    assert not learner.would_stop(None)


def test_a_bad_bound_is_refused():
    with pytest.raises(InvalidInputError, match="max_reproduction_error"):
        ActiveLearner(Point2DWorld(load_task("reach2d")), strategy="random", n_components=4, max_reproduction_error=0.0)


def test_a_rounds_record_holds_the_fidelity_of_the_policy_it_describes():
    """The record of a round that demonstrates is the model fitted before that demonstration."""
    learner = ActiveLearner(Point2DWorld(load_task("reach2d")), strategy="random", n_components=8,
                            stabilizer="calibrated", monitor_starts=20)
    before = [d.states for d in learner.demonstrations]
    errors = reproduction_errors(learner.model, learner.poe, [d.start for d in learner.demonstrations], before)
    rec = learner.round(0, demonstrate=True)
    assert len(learner.demonstrations) == len(before) + 1
    assert rec.reproduction_error == pytest.approx(errors.mean(), rel=1e-12)

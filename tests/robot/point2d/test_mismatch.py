"""A simulated world whose dynamics differ from the task's nominal ones (a mismatched evaluator)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robot.errors import TaskError
from robot.point2d.planning_model import PointPlanningModel
from robot.point2d.rollout import rollout
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task
from robot.point2d.task import SimulatorConfig
from robot.point2d.task_file import parse_task

from tests.robot.point2d.test_planning_model import _policy

MISMATCH = SimulatorConfig(servo_rate=20.0, actuator_gain=0.7)


@pytest.fixture(scope="module")
def tasks():
    nominal = load_task("reach2d")
    return nominal, dataclasses.replace(nominal, simulator=MISMATCH)


def test_the_task_file_declares_the_dynamics_and_round_trips(tasks):
    _, wrong = tasks
    data = wrong.to_dict()
    assert data["dynamics"] == {"servo_rate": 100.0} and data["simulator"] == {"servo_rate": 20.0, "actuator_gain": 0.7,
                                                                           "actuation_noise": 0.0}
    assert parse_task(data) == wrong
    assert wrong.scaled(1000.0).simulator == MISMATCH  # rates and gains carry no length
    for table, key, bad, match in (("dynamics", "servo_rate", 0.0, "servo_rate"), ("simulator", "actuator_gain", -1.0,
                                   "actuator_gain"), ("simulator", "servo_rate", 1e6, "<= 10000"),
                                   ("simulator", "actuation_noise", -0.1, "actuation_noise must be >= 0"),
                                   ("simulator", "actuation_noise", 1.5, "<= 1"),
                                   ("simulator", "mass", 1.0, "unknown key")):
        with pytest.raises(TaskError, match=match):
            parse_task(data | {table: {key: bad}})


def test_the_planning_model_keeps_the_nominal_dynamics(tasks):
    nominal, wrong = tasks
    poe = _policy(nominal, 2, seed=0)
    starts = nominal.sample_free(30, np.random.default_rng(1), nominal.teacher.margin)
    a = PointPlanningModel(nominal).simulate(poe, starts, record=True)
    b = Point2DWorld(wrong).planning_model().simulate(poe, starts, record=True)
    assert all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths))  # the world it does not know


def test_the_simulators_model_agrees_with_mujoco_under_the_mismatch(tasks):
    nominal, wrong = tasks
    poe = _policy(nominal, 4, seed=1)
    starts = nominal.sample_free(60, np.random.default_rng(5), nominal.teacher.margin)
    real = [rollout(wrong, poe, s) for s in starts]
    pred = PointPlanningModel.of_simulator(wrong).simulate(poe, starts)
    same = np.array([p == r.reason for p, r in zip(pred.reasons(), real)])
    assert same.mean() >= 0.95, f"the simulator's model agrees on {same.mean():.1%} of 60 starts"
    nominal_pred = PointPlanningModel(nominal).simulate(poe, starts)
    steps = np.array([r.info["steps"] for r in real])
    # the mismatch is real: the nominal model's step counts miss the simulated world's
    assert np.mean(nominal_pred.steps == steps) < np.mean(pred.steps[same] == steps[same])
    assert np.mean(pred.steps[same] == steps[same]) >= 0.95


NOISE = SimulatorConfig(actuation_noise=0.3)


def test_actuation_noise_is_a_fixed_sequence_per_start_of_the_stated_size():
    from robot.point2d.scene import actuation_noise

    task = dataclasses.replace(load_task("reach2d"), simulator=NOISE)
    a = actuation_noise(task, np.array([0.1, 0.2]), 4000)
    np.testing.assert_array_equal(a, actuation_noise(task, np.array([0.1, 0.2]), 4000))
    assert not np.array_equal(a[:10], actuation_noise(task, np.array([0.1, 0.2 + 1e-12]), 10))
    # brute force: the sample std is sigma x the speed limit, per axis, and the axes are uncorrelated
    np.testing.assert_allclose(a.std(axis=0), 0.3 * task.rollout.max_speed, rtol=0.05)
    assert abs(np.corrcoef(a.T)[0, 1]) < 0.05
    assert actuation_noise(load_task("reach2d"), np.zeros(2), 5) is None


def test_a_noisy_world_is_modelled_by_its_evaluator_not_by_the_strategies_model():
    """The evaluator's model (of_simulator) draws MuJoCo's noise; the strategies' model has none."""
    nominal = load_task("reach2d")
    noisy = dataclasses.replace(nominal, simulator=NOISE)
    poe = _policy(nominal, 4, seed=1)
    starts = nominal.sample_free(40, np.random.default_rng(5), nominal.teacher.margin)
    judged = PointPlanningModel.of_simulator(noisy).simulate(poe, starts, record=True)
    real = [rollout(noisy, poe, s) for s in starts]
    same = np.array([p == r.reason for p, r in zip(judged.reasons(), real)])
    assert same.mean() >= 0.95, f"the noisy world's model agrees with MuJoCo on {same.mean():.1%} of 40 starts"
    for i in np.flatnonzero(same):  # the same path up to the last period (where MuJoCo's contact acts)
        np.testing.assert_allclose(judged.paths[i][:-1], real[i].states[:-1], atol=1e-6)
    strategies = Point2DWorld(noisy).planning_model().simulate(poe, starts, record=True)
    plain = PointPlanningModel(nominal).simulate(poe, starts, record=True)
    assert all(np.array_equal(p, q) for p, q in zip(strategies.paths, plain.paths))
    moved = [i for i, p in enumerate(plain.paths) if len(p) > 2]  # the noise acts from the first period on
    assert len(moved) > 30 and not any(np.array_equal(judged.paths[i], plain.paths[i]) for i in moved)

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
    assert data["dynamics"] == {"servo_rate": 100.0} and data["simulator"] == {"servo_rate": 20.0, "actuator_gain": 0.7}
    assert parse_task(data) == wrong
    assert wrong.scaled(1000.0).simulator == MISMATCH  # rates and gains carry no length
    for table, key, bad, match in (("dynamics", "servo_rate", 0.0, "servo_rate"), ("simulator", "actuator_gain", -1.0,
                                   "actuator_gain"), ("simulator", "servo_rate", 1e6, "<= 10000"),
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

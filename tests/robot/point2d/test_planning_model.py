"""The 2D planning model against MuJoCo: same policy, same start -> same verdict."""

from __future__ import annotations

import numpy as np
import pytest

from models import BGMMPolicy, CalibratedTracker, LinearTracker, ProductOfExperts
from models.errors import ActiveBGMMError, InvalidInputError
from robot.point2d.planning_model import VERDICTS, PointPlanningModel
from robot.point2d.rollout import rollout
from robot.point2d.teacher import PointTeacher
from robot.tasks import load_task


def _policy(task, n_random: int, seed: int):
    """A PoE policy fitted on the task's demonstrations plus ``n_random`` from random starts."""
    teacher = PointTeacher(task)
    rng = np.random.default_rng(seed)
    starts = list(task.starts) + list(task.sample_free(n_random, rng, task.teacher.margin))
    demos = []
    for s in starts:
        try:
            demos.append(teacher.demonstrate(s))
        except ActiveBGMMError:  # a random start without a path: skip it (the teacher's own message)
            continue
    S = np.concatenate([d.states for d in demos])
    A = np.concatenate([d.actions for d in demos])
    pol = BGMMPolicy(8, random_state=seed).fit(S, A)
    return ProductOfExperts(pol, CalibratedTracker(LinearTracker(task.goal_position, task.dt)).fit(S, A))


@pytest.mark.parametrize("layout", ["reach2d", "reach2d_corridor"])
def test_verdicts_agree_with_mujoco_on_200_starts(layout):
    # a policy that fails in every way (collisions, leaving the region, successes) from 200 starts;
    # the pinned rate: at least 95 % the same verdict, and the steps agree where the verdicts do
    task = load_task(layout)
    poe = _policy(task, 4, seed=1)
    rng = np.random.default_rng(5)
    starts = task.sample_free(200, rng, task.teacher.margin)
    pred = PointPlanningModel(task).simulate(poe, starts)
    real = [rollout(task, poe, s) for s in starts]
    same = np.array([p == r.reason for p, r in zip(pred.reasons(), real)])
    assert same.mean() >= 0.95, f"planning model agrees on {same.mean():.1%} of 200 starts"
    steps = np.array([r.info["steps"] for r in real])
    assert np.mean(pred.steps[same] == steps[same]) >= 0.95
    # the test is not vacuous: several verdicts occur
    assert len(set(pred.reasons())) >= 2 and 0.1 < np.mean(pred.success) < 0.95


def test_paths_record_every_state_and_end_where_the_rollout_ends():
    task = load_task("reach2d")
    poe = _policy(task, 2, seed=0)
    starts = task.sample_free(5, np.random.default_rng(0), task.teacher.margin)
    out = PointPlanningModel(task).simulate(poe, starts, record=True)
    for i, s in enumerate(starts):
        r = rollout(task, poe, s)
        assert out.paths[i].shape == (out.steps[i] + 1, 2)
        if out.reasons()[i] == r.reason:
            np.testing.assert_allclose(out.paths[i][-1], r.states[-1], atol=1e-6)


def test_bad_input():
    task = load_task("reach2d")
    model = PointPlanningModel(task)
    with pytest.raises(InvalidInputError, match="starts must be a finite"):
        model.simulate(None, np.array([[np.nan, 0.0]]))
    with pytest.raises(InvalidInputError, match="starts must be a finite"):
        model.simulate(None, np.zeros((3, 3)))

    class Wrong:
        def predict(self, X):
            return np.zeros((len(X), 3))

    with pytest.raises(InvalidInputError, match="policy.predict must return"):
        model.simulate(Wrong(), np.array([[-0.9, 0.8]]))
    with pytest.raises(InvalidInputError, match="Point2DTask"):
        PointPlanningModel("reach2d")
    assert VERDICTS[0] == "success"


class _Beyond:
    """Commands ``factor`` x the task's speed limit on each axis, towards the goal's quadrant."""

    def __init__(self, task, factor: float):
        self.goal, self.u = task.goal_position, factor * task.rollout.max_speed

    def predict(self, X):
        return self.u * np.sign(self.goal - X)


@pytest.mark.parametrize("gain", [1.0, 0.7])
def test_commands_beyond_the_speed_limit_are_clipped_as_mujoco_clips_them(gain):
    """A policy that commands 3x the limit: the model's paths are MuJoCo's, and no period moves faster
    than the task's limit (``[rollout] max_speed``, times the realised gain) allows."""
    import dataclasses

    from robot.point2d.task import SimulatorConfig

    task = dataclasses.replace(load_task("reach2d"), simulator=SimulatorConfig(actuator_gain=gain))
    policy = _Beyond(task, 3.0)
    starts = np.array([[-0.9, -0.9], [0.9, 0.9], [0.0, -0.9], [0.6, 0.0]])
    out = PointPlanningModel.of_simulator(task).simulate(policy, starts, record=True)
    for i, s in enumerate(starts):
        real = rollout(task, policy, s)
        assert out.reasons()[i] == real.reason
        np.testing.assert_allclose(out.paths[i][:-1], real.states[:-1], atol=1e-9)
        step = np.abs(np.diff(out.paths[i], axis=0))
        limit = gain * task.rollout.max_speed * task.dt
        assert np.all(step <= limit + 1e-12)
        assert np.max(step) > 0.9 * limit  # the clip is reached: the test bites

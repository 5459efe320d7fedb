"""Policy rollouts in the 2D MuJoCo world: success, collisions, timeouts and their reasons, input errors."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InfeasibleError, InvalidInputError
from robot.point2d import POINT_RADIUS, held_out_starts, rollout, success_rate
from robot.tasks import load_task


class Proportional:
    """``u = k (target - x)``, saturated at ``vmax``; ``sample`` adds Gaussian noise."""

    def __init__(self, target, k: float = 2.0, vmax: float = 0.5, noise: float = 0.05):
        self.target, self.k, self.vmax, self.noise = np.asarray(target, float), k, vmax, noise

    def predict(self, X):
        u = self.k * (self.target - X)
        n = np.linalg.norm(u, axis=1, keepdims=True)
        return u * np.minimum(1.0, self.vmax / np.maximum(n, 1e-12))

    def sample(self, X, rng):
        return self.predict(X) + self.noise * rng.standard_normal(X.shape)


class Constant:
    def __init__(self, u):
        self.u = np.asarray(u, float)

    def predict(self, X):
        return np.tile(self.u, (len(X), 1))

    def sample(self, X, rng):
        return self.predict(X)


def test_rollout_of_proportional_controller_succeeds(free_task):
    policy = Proportional(free_task.goal)
    r = rollout(free_task, policy, np.array([-0.9, 0.6]))
    assert r.success and r.reached and not r.collided and r.reason == ""
    np.testing.assert_allclose(r.states[0], [-0.9, 0.6])
    assert len(r.actions) == len(r.states) - 1
    assert free_task.reached(r.states[-1]) and not free_task.reached(r.states[-2])
    rs = rollout(free_task, policy, np.array([-0.9, 0.6]), mode="sample",
                 rng=np.random.default_rng(0))
    assert rs.success and not np.allclose(rs.actions[:5], r.actions[:5])
    starts = held_out_starts(free_task)
    assert success_rate(free_task, policy, starts) == 1.0


def test_rollout_into_obstacle_reports_collision():
    task = load_task("reach2d")
    o = task.obstacles[0]
    start = np.array([-0.9, o.center[1]])
    r = rollout(task, Constant([0.5, 0.0]), start)
    assert not r.success and r.collided and r.reason == "collision"
    assert not r.reached
    assert task.clearance(r.states[-1]) < POINT_RADIUS + 0.5 * task.dt  # at the wall
    assert np.all(task.clearance(r.states[:-2]) > POINT_RADIUS)
    # P-control straight to the goal goes through the walls from the task's starts
    assert not rollout(task, Proportional(task.goal), task.starts[0]).success


def test_rollout_failure_reasons(free_task):
    start = np.array([-0.5, 0.0])
    r = rollout(free_task, Constant([0.0, 0.0]), start, max_time=1.0)
    assert r.reason == "timeout" and len(r.actions) == 20 and not r.success
    r = rollout(free_task, Constant([-1.0, 0.0]), start)
    assert r.reason == "left region" and r.states[-1][0] < -1.0
    r = rollout(free_task, Constant([np.nan, 0.0]), start)
    assert r.reason == "invalid action" and len(r.actions) == 0
    # commands are clipped to the actuator range
    r = rollout(free_task, Constant([50.0, 0.0]), start)
    assert np.all(np.abs(r.actions) <= free_task.rollout.max_speed)


def test_rollout_input_errors(free_task):
    task = load_task("reach2d")
    with pytest.raises(InvalidInputError, match="mode"):
        rollout(free_task, Constant([0, 0]), np.zeros(2), mode="greedy")
    with pytest.raises(InfeasibleError, match="in collision"):
        rollout(task, Constant([0, 0]), np.array(task.obstacles[0].center))
    with pytest.raises(InfeasibleError, match="outside the region"):
        rollout(task, Constant([0, 0]), np.array([1.5, 0.0]))
    with pytest.raises(InvalidInputError, match=r"must return \(1, 2\)"):
        rollout(free_task, Constant([0.0, 0.0, 0.0]), np.zeros(2))
    with pytest.raises(InvalidInputError, match=r"starts must be"):
        success_rate(free_task, Constant([0, 0]), np.zeros((0, 2)))


def test_a_still_policy_times_out_where_it_starts():
    """A zero command from every held-out start: each rollout runs its whole horizon without moving."""
    task = load_task("reach2d")
    starts = held_out_starts(task)
    policy = Constant([0.0, 0.0])
    for s in starts:
        r = rollout(task, policy, s, max_time=100 * task.dt)
        assert r.reason == "timeout" and not r.success and len(r.actions) == 100
        np.testing.assert_allclose(r.states, np.tile(s, (len(r.states), 1)), atol=1e-12)

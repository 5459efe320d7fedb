"""The task-space policy: cup-pose features and Jacobian against pinocchio, the IK layer, the region of interest."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from robot.errors import TaskError
from robot.panda.feasibility import feasibility_margin, infeasibility
from robot.panda.kinematics import frame_pose, tilt
from robot.panda.model import HAND_FRAME
from robot.panda.rollout import world_for
from robot.panda.starts import RegionStartSampler
from robot.panda.task_space import CupFeatures, TaskSpacePolicy, to_task_space
from robot.tasks.loader import task_from_dict

TASKS = Path(__file__).resolve().parents[3] / "robot" / "tasks"


def _pin_features(panda, task, q):
    """φ(q) from pinocchio's frame placement: an implementation independent of the CasADi FK."""
    p, R = frame_pose(panda, q, HAND_FRAME, task.cup.placement)
    return np.r_[p, np.arctan2(R[1, 0], R[0, 0])], np.array([R[0, 2], R[1, 2]])


@pytest.fixture(scope="module")
def features(panda, task):
    return CupFeatures(panda, task.cup.placement)


@pytest.fixture(scope="module")
def roi_data():
    data = tomllib.loads((TASKS / "panda_box.toml").read_text())
    data["policy"] = {"space": "task"}
    data["region_of_interest"] = [
        {"low": [0.30, -0.50, 0.34, 0.3], "high": [0.85, -0.25, 0.66, 1.6]},
        {"low": [0.11, -0.25, 0.34, -0.5], "high": [0.35, 0.25, 0.66, 1.2]},
    ]
    return data


def test_features_and_jacobian_match_pinocchio(panda, task, features):
    rng = np.random.default_rng(0)
    Q = rng.uniform(task.low, task.high, (20, 7))
    Phi = features(Q)
    h = 1e-6
    for q, phi in zip(Q, Phi):
        ref, r_ref = _pin_features(panda, task, q)
        assert np.allclose(phi, ref, atol=1e-12)
        f, r, J = features.evaluate(q)
        assert np.allclose(f, ref, atol=1e-12) and np.allclose(r, r_ref, atol=1e-12)
        fd = np.empty((6, 7))
        for j in range(7):
            e = np.zeros(7)
            e[j] = h
            (fp, rp), (fm, rm) = _pin_features(panda, task, q + e), _pin_features(panda, task, q - e)
            fd[:, j] = np.r_[fp - fm, rp - rm] / (2 * h)
        # central differences: truncation ~h² ≈ 1e-12, round-off ~1e-16/h = 1e-10; 1e-7 is a factor > 100
        assert np.max(np.abs(J - fd)) < 1e-7


def test_ik_layer_realises_the_feature_velocity_and_holds_the_cup_upright(panda, task, features):
    rng = np.random.default_rng(1)
    starts = task.starts
    goal = np.r_[task.target.position, task.target.yaw]

    class Toward:
        """A task-space policy driving the cup toward the target pose at 0.1 m/s (and 0.3 rad/s)."""

        def predict(self, Phi):
            d = goal - Phi
            return d / np.maximum(np.linalg.norm(d[:, :3], axis=1, keepdims=True) / 0.1, 1.0) * np.r_[1, 1, 1, 3]

    layer = TaskSpacePolicy(Toward(), features, task.target.configuration)
    for q in starts[rng.choice(len(starts), 5, replace=False)]:
        phi0 = features(q[None])[0]
        v = Toward().predict(phi0[None])[0]
        qd = layer.joint_velocity(q, v)
        _, r, J = features.evaluate(q)
        # the damped least squares realises the task rows up to the damping's bias (λ² = 4e-4)
        assert np.allclose(J[:4] @ qd, v, atol=2e-2 * max(1.0, np.abs(v).max()))
        for _ in range(60):  # 3 s of kinematic integration at dt = 0.05
            q = q + task.dt * layer.predict(q[None])[0]
            assert tilt(frame_pose(panda, q, HAND_FRAME, task.cup.placement)[1]) < 0.25 * task.tolerances.tilt
        assert np.linalg.norm(features(q[None])[0][:3] - phi0[:3]) > 0.05  # it moved toward the target


def test_to_task_space_maps_actions_by_the_jacobian(panda, task, features):
    from robot.demonstration import Demonstration

    rng = np.random.default_rng(2)
    Q = task.starts[:3] + rng.normal(0, 0.01, (3, 7))
    U = rng.normal(0, 0.2, (3, 7))
    d = to_task_space(Demonstration(Q, U, Q[0], task.dt, True), features)
    h = 1e-6
    for q, u, s, a in zip(Q, U, d.states, d.actions):
        assert np.allclose(s, _pin_features(panda, task, q)[0], atol=1e-12)
        fd = (_pin_features(panda, task, q + h * u)[0] - _pin_features(panda, task, q - h * u)[0]) / (2 * h)
        assert np.allclose(a, fd, atol=1e-7)
    assert np.array_equal(d.start, Q[0])


@pytest.fixture(scope="module")
def roi_task(roi_data):
    return task_from_dict(copy.deepcopy(roi_data), "roi")


def test_region_sampler_returns_feasible_upright_starts_in_the_region(roi_task, panda):
    task = roi_task
    world = world_for(task)
    sampler = RegionStartSampler(task, lambda q: feasibility_margin(task, world, q))
    rng = np.random.default_rng(3)
    region = task.region_of_interest
    for _ in range(4):
        q = sampler.sample(rng)
        assert infeasibility(task, q, world) is None  # limits, tilt, FCL clearance with the margin
        assert np.all(q >= task.low) and np.all(q <= task.high)
        phi = _pin_features(panda, task, q)[0]
        assert region.contains(phi[None], tol=1e-3)[0]


def test_unknown_policy_space_is_refused_at_load(roi_data):
    data = copy.deepcopy(roi_data)
    data["policy"] = {"space": "cartesian"}
    with pytest.raises(TaskError, match="policy.space must be one of joint, task"):
        task_from_dict(data, "bad.toml")


def test_region_without_a_feasible_start_is_refused_at_load(roi_data):
    data = copy.deepcopy(roi_data)
    # reachable cup poses, but inside the pedestal: every IK solution is in collision
    data["region_of_interest"] = [{"low": [0.57, -0.03, 0.12, 1.4], "high": [0.63, 0.03, 0.18, 1.7]}]
    with pytest.raises(TaskError, match="region_of_interest: .*no feasible upright start"):
        task_from_dict(data, "far.toml")


@pytest.mark.parametrize("box, message", [
    ({"low": [0.3, -0.5, 0.34], "high": [0.85, -0.25, 0.66]}, "must be a list of 4 numbers"),
    ({"low": [0.3, -0.5, 0.34, 1.0], "high": [0.85, -0.25, 0.66, 1.0]}, "cup_yaw range .* is empty"),
    ({"low": [0.3, -0.5, 0.34, 1.0]}, "missing key region_of_interest\\[0\\].high"),
])
def test_malformed_region_is_refused_at_load(roi_data, box, message):
    data = copy.deepcopy(roi_data)
    data["region_of_interest"] = [box]
    with pytest.raises(TaskError, match=message):
        task_from_dict(data, "bad.toml")


def test_task_round_trips_with_the_new_sections(roi_task):
    task = roi_task
    again = task_from_dict(task.to_dict(), "again")
    assert again.to_dict() == task.to_dict()
    assert again.policy_space == "task" and again.region_of_interest.n_boxes == 2


def test_world_rolls_a_task_space_policy_out_through_the_ik_layer(task):
    from models.errors import InvalidInputError
    from robot.panda.world import PandaWorld

    assert task.policy_space == "task"  # the built-in task's default
    world = PandaWorld(task)

    class Constant:
        def __init__(self, u):
            self.u = np.asarray(u, float)

        def predict(self, X):
            return np.tile(self.u, (len(X), 1))

    start = task.starts[0]
    r = world.rollout(Constant(np.zeros(4)), start, max_time=0.5)  # hold the cup still: a timeout, upright
    assert r.reason == "timeout" and r.info["max_tilt"] < 0.1 * task.tolerances.tilt
    assert np.abs(r.states[-1] - start).max() < 0.05  # only the null-space posture pull moves the arm
    with pytest.raises(InvalidInputError, match=r"\(1, 4\) cup-pose velocities, got \(1, 7\)"):
        world.rollout(Constant(np.zeros(7)), start)

"""The Panda's query terms against numpy and finite differences; queries checked by independent means."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.special import log_ndtr  # noqa: E402

from models import BGMMPolicy  # noqa: E402
from planner.query import QueryPlanner  # noqa: E402
from planner.target import Target  # noqa: E402
from planner.terms import JointLimits, UprightPrior  # noqa: E402
from robot.panda.kinematics import frame_pose, symbolic_fk, tilt, tilt_versine  # noqa: E402
from robot.panda.model import HAND_FRAME  # noqa: E402
from robot.panda.problem import panda_problem  # noqa: E402
from robot.panda.scene import build_scene  # noqa: E402
from robot.panda.world import PandaWorld  # noqa: E402
from robot.registry import DEFAULTS, planner_defaults  # noqa: E402

from _panda_reference import MARGIN_TOL, TWO_SIDED_TOL, CoalReference, mujoco_contact_distances  # noqa: E402
from robot.tasks import load_task  # noqa: E402

D = DEFAULTS["panda"]


@pytest.fixture(scope="module")
def world():
    return PandaWorld(load_task("panda"), seed=0)


def _fd_gradient(target, X, h=1e-6):
    return np.column_stack(
        [(target.evaluate(X + h * e) - target.evaluate(X - h * e)) / (2 * h) for e in np.eye(X.shape[1])]
    )


def test_joint_limit_term_matches_log_ndtr_and_finite_differences(world):
    lo, hi = world.panda.lower, world.panda.upper
    term = JointLimits(lo, hi, sigma=0.05)
    target = Target([term], dim=7)
    rng = np.random.default_rng(0)
    Q = rng.uniform(lo - 0.3, hi + 0.3, (40, 7))
    ref = np.sum(log_ndtr((Q - lo) / 0.05) + log_ndtr((hi - Q) / 0.05), axis=1)
    np.testing.assert_allclose(target.evaluate(Q), ref, rtol=1e-6, atol=2e-6)
    Qin = rng.uniform(lo + 0.01, hi - 0.01, (20, 7))
    np.testing.assert_allclose(target.gradient(Qin), _fd_gradient(target, Qin), rtol=1e-4, atol=1e-4)


def test_upright_term_matches_pinocchio_tilt_and_finite_differences(world):
    task = world.task
    fk = symbolic_fk(world.panda, HAND_FRAME, task.cup.placement)
    target = Target([UprightPrior(lambda q: tilt_versine(fk(q)[1]), sigma=0.1)], dim=7)
    rng = np.random.default_rng(1)
    Q = rng.uniform(task.low, task.high, (30, 7))
    th = np.array([tilt(frame_pose(world.panda, q, HAND_FRAME, task.cup.placement)[1]) for q in Q])
    np.testing.assert_allclose(target.evaluate(Q), -(1 - np.cos(th)) / 0.1**2, atol=1e-9)
    np.testing.assert_allclose(target.gradient(Q), _fd_gradient(target, Q), rtol=1e-5, atol=1e-5)
    # yaw about the vertical is free: the starts are upright, their term is ~0
    assert np.all(target.evaluate(task.starts) > -0.01)


@pytest.fixture(scope="module")
def planned(world):
    demos = [world.to_policy_space(world.demonstrate(s)) for s in world.initial_starts()]  # the task's policy space
    policy = BGMMPolicy(D["n_components"], random_state=0).fit(
        np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
    )
    problem = panda_problem(world.task, policy, world=world)
    planner = QueryPlanner(
        problem.terms, problem.constraints, problem.low, problem.high, feasibility=problem.feasibility,
        **planner_defaults("panda"),
    )
    return problem, planner, planner.plan(n_queries=3)


def test_every_query_is_feasible_by_independent_checks(world, planned):
    _, _, result = planned
    task = world.task
    model = build_scene(world.panda, task)
    data = mujoco.MjData(model)
    ref = CoalReference(world.panda, task)  # shares no code with the planner's CollisionWorld
    margin = task.tolerances.collision_margin
    closest = []
    for q in result.candidates:
        x = np.array(q.x)
        assert np.all(x >= world.panda.lower) and np.all(x <= world.panda.upper)
        closest.append(ref.min_distance(x, world.collision.pairs))
        assert closest[-1] >= margin - TWO_SIDED_TOL
        assert tilt(task.cup_pose(x)[1]) <= task.tolerances.tilt + 1e-9
        # MuJoCo reports every contact closer than the margin, with its distance
        near = mujoco_contact_distances(model, data, x, margin)
        assert all(dist >= margin - MARGIN_TOL for dist in near.values()), near
    # the margin is what holds the optima back: some candidate sits on it (a -3 mm shift would show)
    assert min(closest) <= margin + 1e-3


def test_queries_converged_and_are_local_maxima(world, planned):
    problem, planner, result = planned
    rng = np.random.default_rng(0)
    for q in result.queries:
        assert q.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        x = np.array(q.x)
        ball = x + 0.01 * rng.uniform(-1, 1, (300, 7))
        ok = np.array([problem.feasibility(b) >= 0 for b in ball])
        assert ok.sum() >= 30  # not vacuous (measured: 146-300 of the 300 are feasible)
        assert planner.target.evaluate(ball[ok]).max() <= q.log_target + 1e-6


def test_best_query_beats_many_random_feasible_configurations(world, planned):
    _, planner, result = planned
    rng = np.random.default_rng(2)
    samples = np.array([world.uniform_start(rng) for _ in range(300)])
    assert result.best.log_target >= planner.target.evaluate(samples).max()

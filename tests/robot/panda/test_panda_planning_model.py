"""The Panda's kinematic planning model against MuJoCo, the batched contact check against FCL's distances."""

from __future__ import annotations

import copy
import os

import numpy as np
import pytest
from scipy.optimize import linprog

from models import BGMMPolicy, ProductOfExperts
from models.errors import InvalidInputError
from planner.loop import kind_tracker
from robot.demonstration import Demonstration
from robot.panda.batch_collision import BatchCollisionCheck
from robot.panda.oriented_box import OrientedBox, boxes_overlap
from robot.panda.planning_model import VERDICTS, ArmPlanningModel
from robot.panda.world import PandaWorld
from robot.tasks.loader import task_from_dict

FULL = os.environ.get("ACTIVE_BGMM_FULL") == "1"
SPACES = ("task", "joint")


@pytest.fixture(scope="module")
def worlds(task):
    """One world per policy space, on the same task file."""
    out = {}
    for space in SPACES:
        data = copy.deepcopy(task.to_dict())
        data["policy"] = {"space": space}
        out[space] = PandaWorld(task_from_dict(data, f"panda_box ({space})"))
    return out


@pytest.fixture(scope="module")
def demonstrations(worlds):
    """The teacher's demonstrations from the task's 11 initial starts (joint space, ~20 s)."""
    world = worlds["task"]
    return [world.demonstrate(s) for s in world.initial_starts()]


@pytest.fixture(scope="module")
def policies(worlds, demonstrations):
    """Per space, the loop's executed policy at its first round: BGMM (20 components) x calibrated tracker."""
    out = {}
    for space, world in worlds.items():
        demos = [world.to_policy_space(d) for d in demonstrations]
        S, A = np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
        policy = BGMMPolicy(world.defaults["n_components"], random_state=0).fit(S, A)
        tracker = kind_tracker(world.stabilizer(), world.defaults).fit(S, A)
        out[space] = ProductOfExperts(policy, tracker)
    return out


def _region_starts(world, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([world.random_start(rng) for _ in range(n)])


@pytest.fixture(scope="module")
def starts(worlds):
    """20 region-of-interest starts (the loop's monitor and candidates are drawn the same way)."""
    return _region_starts(worlds["task"], 20, seed=5)


@pytest.fixture(scope="module")
def models(worlds, demonstrations):
    """Per space, the loop's planning model: the kinematic model with the servo gain of the demonstrations."""
    return {space: world.kinematic_model().calibrated(demonstrations) for space, world in worlds.items()}


def _agreement(world, policy, starts, model):
    pred = model.simulate(policy, starts).reasons()
    real = [world.rollout(policy, s).reason for s in starts]
    verdict = np.mean([p == r for p, r in zip(pred, real)])
    success = np.mean([(p == "") == (r == "") for p, r in zip(pred, real)])
    return verdict, success, pred, real


@pytest.mark.parametrize("space", SPACES)
def test_verdicts_agree_with_mujoco_on_20_starts(worlds, policies, models, starts, space):
    """Measured: task space 19/20 verdicts (19/20 success vs failure), joint space 18/20 (20/20)."""
    verdict, success, pred, real = _agreement(worlds[space], policies[space], starts, models[space])
    assert verdict >= 0.9 and success >= 0.9, f"{space}: verdicts {verdict:.0%}, success {success:.0%}\n{pred}\n{real}"
    assert len(set(real)) >= 2  # not vacuous: several outcomes occur


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="100 MuJoCo rollouts per space take ~2 min; ACTIVE_BGMM_FULL=1 runs them")
@pytest.mark.parametrize("space", SPACES)
def test_verdicts_agree_with_mujoco_on_100_starts(worlds, policies, models, space):
    """The pinned rate, for the loop's first-round policy and model (the servo gain of the 11 initial
    demonstrations, the per-axis tracker in task space). Measured on these 100 starts: task space 96 %
    of the verdicts (96 % success vs failure; all 4 disagreements MuJoCo contacts the model does not
    see), joint space 92 % (94 %); the kinematic ``α = 1`` on the same policies 97 % (98 %) and 92 %
    (95 %). Here, at 11 demonstrations, the policies arrive well within the time limit, so the gain
    changes few verdicts; it matters for the slower policies of later rounds (docs/benchmarks.md).
    The rest: FCL's one hull per link (MuJoCo:
    one per mesh) and MuJoCo's contacts within a period."""
    starts = _region_starts(worlds["task"], 100, seed=0)
    verdict, success, pred, real = _agreement(worlds[space], policies[space], starts, models[space])
    assert verdict >= 0.9 and success >= 0.9, f"{space}: verdicts {verdict:.0%}, success {success:.0%}"


@pytest.mark.parametrize("space", SPACES)
def test_batch_equals_one_by_one(worlds, policies, starts, space):
    """Without the clearance barrier the batch is the rows one by one, to round-off.

    The policy's batched linear algebra may round the last bit differently with the batch size; through
    the barrier that bit can grow: FCL's GJK distance of two nearly parallel faces carries ~1e-4 m of
    noise that changes with a 1e-16 change of ``q`` (measured: 0.1 mm on a hand-wall pair at 5 mm, one
    start of these six then arrived one step later), so with it only the verdicts are compared.
    """
    world = worlds[space]
    barrier, world.barrier = world.barrier, None
    try:
        model = world.kinematic_model()
        batch = model.simulate(policies[space], starts[:6], record=True)
        for i, s in enumerate(starts[:6]):
            one = model.simulate(policies[space], s[None], record=True)
            assert one.verdicts[0] == batch.verdicts[i] and one.steps[0] == batch.steps[i]
            np.testing.assert_allclose(one.configurations[0], batch.configurations[i], rtol=0, atol=1e-12)
            np.testing.assert_allclose(one.paths[0], batch.paths[i], rtol=0, atol=1e-12)
    finally:
        world.barrier = barrier
    batch = model.simulate(policies[space], starts[:6])
    ones = [model.simulate(policies[space], s[None]).verdicts[0] for s in starts[:6]]
    assert list(batch.verdicts) == ones


def test_paths_are_in_the_policy_space_and_configurations_follow_the_kinematic_rule(worlds, policies, starts):
    world = worlds["task"]
    out = world.kinematic_model().simulate(policies["task"], starts[:3], record=True)
    panda, dt = world.panda, world.task.dt
    for i in range(3):
        Q = out.configurations[i]
        assert Q.shape == (out.steps[i] + 1, 7) and np.array_equal(Q[0], starts[i])
        np.testing.assert_allclose(out.paths[i], world.features(Q), atol=1e-12)  # φ(q) of every visited q
        U = world.executable(policies["task"]).predict(Q[:-1])
        U = np.clip(U, -panda.velocity_limit, panda.velocity_limit)
        np.testing.assert_allclose(Q[1:], np.clip(Q[:-1] + dt * U, panda.lower, panda.upper), atol=1e-12)
    joint = worlds["joint"].kinematic_model().simulate(policies["joint"], starts[:2], record=True)
    assert all(np.array_equal(p, c) for p, c in zip(joint.paths, joint.configurations))


def _synthetic(world, gain, rng, n=3, T=30):
    """Demonstrations whose every period moves ``gain`` of its (speed-clipped) command."""
    panda, dt = world.panda, world.task.dt
    demos = []
    for _ in range(n):
        U = rng.normal(0, 0.5, (T, 7))
        Q = [world.task.starts[0] + rng.normal(0, 0.1, 7)]
        for u in U[:-1]:
            Q.append(Q[-1] + gain * dt * np.clip(u, -panda.velocity_limit, panda.velocity_limit))
        demos.append(Demonstration(np.array(Q), U, Q[0], dt, True))
    return demos


def test_servo_gain_is_identified_from_the_demonstrations(worlds, demonstrations):
    """``calibrated``: the least-squares ratio of realised to commanded displacement, exact on synthetic
    demonstrations; periods whose target leaves the joint limits do not count."""
    world = worlds["joint"]
    model = world.kinematic_model()
    assert model.gain == 1.0
    rng = np.random.default_rng(0)
    demos = _synthetic(world, 0.6, rng)
    fitted = model.calibrated(demos)
    assert fitted is not model and model.gain == 1.0  # a new model; the world's own is untouched
    assert fitted.gain == pytest.approx(0.6, abs=1e-12)
    # periods pushed against a joint limit (the target clipped, the arm held there) are left out
    panda, dt = world.panda, world.task.dt
    U = rng.normal(0, 0.2, (30, 7))
    U[:15, 0] = 5.0  # joint 1 at its upper limit and commanded beyond it for 15 periods, then back
    U[15:, 0] = -0.3
    Q = [np.r_[panda.upper[0], world.task.starts[0][1:]]]
    for u in U[:-1]:
        Q.append(np.minimum(Q[-1] + 0.6 * dt * np.clip(u, -panda.velocity_limit, panda.velocity_limit), panda.upper))
    held = Demonstration(np.array(Q), U, Q[0], dt, True)
    assert np.all(held.states[:16, 0] == panda.upper[0])
    assert model.calibrated([held, *demos]).gain == pytest.approx(0.6, abs=1e-12)
    # no motion commanded: nothing to identify, the same model
    still = Demonstration(np.tile(Q[0], (5, 1)), np.zeros((5, 7)), Q[0], dt, True)
    assert model.calibrated([still]) is model
    # demonstrations that move against their commands are refused with the ratio
    with pytest.raises(InvalidInputError, match=r"realise -1 of their commanded joint displacement"):
        model.calibrated(_synthetic(world, -1.0, rng))
    for bad in (0.0, -0.5, 2.5, float("nan")):
        with pytest.raises(InvalidInputError, match=r"gain must be in \(0, 2\]"):
            ArmPlanningModel(world.task, world.collision, gain=bad)
    # the teacher's MuJoCo demonstrations: the servos reach two thirds of each period's target
    assert 0.6 < model.calibrated(demonstrations).gain < 0.7


def test_the_calibrated_model_follows_mujoco_where_the_kinematic_one_runs_ahead(worlds, demonstrations, starts):
    """Base and wrist yaw at a constant speed until the cup tilts or the arm touches something: MuJoCo
    and the calibrated model end the same way within 2 periods, the kinematic model (``α = 1``) a
    third sooner. Measured on these 4 starts: MuJoCo 21, 21, 19, 19 periods; calibrated 23, 21, 20, 20;
    kinematic 15, 14, 13, 13."""
    world = worlds["joint"]
    fitted = world.kinematic_model().calibrated(demonstrations)
    u = np.zeros(7)
    u[0], u[6] = 0.1, -0.2
    ours = fitted.simulate(Constant(u), starts[:4], max_time=2.0, record=True)
    kin = world.kinematic_model().simulate(Constant(u), starts[:4], max_time=2.0)
    for i, s in enumerate(starts[:4]):
        real = world.rollout(Constant(u), s, max_time=2.0)
        n = len(real.states) - 1
        assert real.reason in ("tilted", "collision") and ours.reasons()[i] == real.reason
        assert abs(ours.steps[i] - n) <= 2 and kin.steps[i] <= 0.75 * n
    Q = ours.configurations[0]
    np.testing.assert_allclose(np.diff(Q[:, 0]), fitted.gain * world.task.dt * u[0], rtol=1e-9)


class Constant:
    """A joint-space policy with one command everywhere."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def predict(self, X):
        return np.tile(self.u, (len(X), 1))


def test_stopping_rules_on_hand_checkable_motions(worlds, starts):
    world = worlds["joint"]
    model, task = world.kinematic_model(), world.task
    # at the target configuration: success before any step
    out = model.simulate(Constant(np.zeros(7)), np.array([task.target.configuration]))
    assert out.reasons() == [""] and out.steps[0] == 0
    # at rest elsewhere: a timeout after max_time / dt periods, the arm unmoved
    out = model.simulate(Constant(np.zeros(7)), starts[:2], max_time=0.5, record=True)
    assert out.reasons() == ["timeout", "timeout"] and list(out.steps) == [10, 10]
    assert np.array_equal(out.configurations[0][-1], starts[0])
    # a non-finite command: invalid action, no step
    out = model.simulate(Constant(np.full(7, np.nan)), starts[:1])
    assert out.reasons() == ["invalid action"] and out.steps[0] == 0
    # joint 2 swinging back at its speed limit (the clip): the cup tilts or the arm hits something
    u = np.zeros(7)
    u[1] = -10.0
    out = model.simulate(Constant(u), starts[:1], record=True)
    assert out.reasons()[0] in ("collision", "tilted")
    Q = out.configurations[0]
    np.testing.assert_allclose(np.diff(Q[:, 1])[Q[1:, 1] > world.panda.lower[1]], -task.dt * world.panda.velocity_limit[1])
    assert VERDICTS[0] == "success" and set(VERDICTS[1:]) == {"collision", "tilted", "timeout", "invalid action"}


def test_bad_input(worlds, starts):
    world = worlds["joint"]
    model = world.kinematic_model()
    for bad in (np.zeros((2, 6)), np.zeros(7), np.r_[starts[0][:6], np.nan][None]):
        with pytest.raises(InvalidInputError, match=r"starts must be a finite \(N, 7\) array"):
            model.simulate(Constant(np.zeros(7)), bad)
    with pytest.raises(InvalidInputError, match=r"the executed policy must return \(1, 7\), got \(1, 4\)"):
        model.simulate(Constant(np.zeros(4)), starts[:1])
    with pytest.raises(InvalidInputError, match="max_time must be finite and > 0"):
        model.simulate(Constant(np.zeros(7)), starts[:1], max_time=0.0)
    with pytest.raises(InvalidInputError, match="needs a CollisionWorld"):
        ArmPlanningModel(world.task, "world")
    # task space: a policy acting in the wrong space is refused by the IK layer
    with pytest.raises(InvalidInputError, match=r"\(1, 4\) cup-pose velocities, got \(1, 7\)"):
        worlds["task"].kinematic_model().simulate(Constant(np.zeros(7)), starts[:1])
    assert world.kinematic_model() is model  # built once per world


def test_batched_contact_check_equals_fcl_signed_distances(worlds):
    world = worlds["joint"]
    task, collision = world.task, world.collision
    check = BatchCollisionCheck(collision)
    rng = np.random.default_rng(0)
    # perturbed starts (many near the box, the post and the table) and uniform configurations
    Q = np.concatenate([task.starts[rng.integers(len(task.starts), size=150)] + rng.normal(0, 0.3, (150, 7)),
                        rng.uniform(task.low, task.high, (50, 7))])
    Q = np.clip(Q, world.panda.lower, world.panda.upper)
    D = np.array([collision.distances(q) for q in Q])
    assert 0.1 < np.mean((D < 0).any(axis=1)) < 0.9  # both kinds occur
    np.testing.assert_array_equal(check(Q), (D < 0).any(axis=1))
    # the broad phase never drops a penetrating pair
    R, p = check.poses(Q)
    assert np.all(check.candidates(R, p)[D < 0])


def test_boxes_overlap_against_a_linear_program():
    """Two boxes intersect iff some x satisfies |A_iᵀ(x − c_i)| ≤ e_i for both (an LP feasibility problem)."""
    rng = np.random.default_rng(1)
    n, found = 300, []
    C1, C2 = rng.normal(0, 0.25, (n, 3)), rng.normal(0, 0.25, (n, 3))
    E1, E2 = rng.uniform(0.02, 0.4, (n, 3)), rng.uniform(0.02, 0.4, (n, 3))
    A1 = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    A2 = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    A2[: n // 4] = A1[: n // 4]  # parallel faces and edges: the degenerate cross axes
    got = boxes_overlap(C1, A1, E1, C2, A2, E2)
    for k in range(n):
        G = np.vstack([A1[k].T, -A1[k].T, A2[k].T, -A2[k].T])
        h = np.concatenate([E1[k] + A1[k].T @ C1[k], E1[k] - A1[k].T @ C1[k],
                            E2[k] + A2[k].T @ C2[k], E2[k] - A2[k].T @ C2[k]])
        found.append(linprog(np.zeros(3), A_ub=G, b_ub=h, bounds=[(None, None)] * 3).status == 0)
    np.testing.assert_array_equal(got, found)
    assert 0.2 < np.mean(found) < 0.8
    # the box around points contains them
    P = rng.normal(0, [0.3, 0.1, 0.05], (200, 3)) @ A1[0].T
    box = OrientedBox.around(P)
    assert np.all(np.abs((P - box.centre) @ box.axes) <= box.half + 1e-12)
    with pytest.raises(InvalidInputError, match="orthonormal"):
        OrientedBox(np.zeros(3), 2 * np.eye(3), np.ones(3))


@pytest.mark.parametrize("name", ["rollout_uncertainty", "visits"])
def test_rollout_strategies_run_on_the_panda_with_its_planning_model(worlds, demonstrations, name):
    """The loop uses the kinematic model on the Panda: the monitor, ``auto``'s choice and the rollout
    strategies; every query is an admissible start; the kind's default is ``visits`` (measured)."""
    from planner.loop import ActiveLearner, default_strategy
    from planner.strategies import make_strategy

    world = worlds["task"]
    assert default_strategy(world) == "visits"
    learner = ActiveLearner(world, strategy=name, seed=0, monitor_q=False, monitor_starts=8,
                            demonstrations=list(demonstrations), evaluate=lambda policy: 0.0)
    assert learner.strategy.n_candidates == world.defaults["n_candidates"]
    # the loop's planning model carries the servo gain of the demonstrations it holds
    assert learner.model.gain == world.kinematic_model().calibrated(demonstrations).gain < 1.0
    # the cup twist's mixed units: one tracker variance per axis (joint space: one for all)
    assert world.defaults["tracker_axes"] == "per-axis"
    assert learner.tracker.slope_.shape == (4,)
    assert worlds["joint"].defaults["tracker_axes"] == "isotropic"
    # the task space's measured stabilizer is the calibrated tracker (auto never chose the fixed one there);
    # the joint space keeps auto
    assert learner.stabilizer == learner.stabilizer_used == "calibrated"
    assert worlds["joint"].defaults["stabilizer"] == "auto"
    # the loop's cores (planner_options n_jobs, default all) split the model's rollouts
    assert learner.model.n_jobs == learner.n_jobs
    learner.strategy = make_strategy(name, n_candidates=12)  # the test's budget (a region start is ~0.19 s of IK)
    assert 0.0 <= learner.predicted_success() <= 1.0 and learner.stabilizer_used in ("calibrated", "fixed")
    _, res = learner.propose(2)
    assert len(res.queries) >= 2 and 0.0 <= res.info["predicted_success"] <= 1.0
    for q in res.queries:
        assert world.feasibility_margin(q) >= 0.0


def test_rollouts_split_over_processes_equal_one_process(models, policies, starts):
    """``parallel(2)`` forks two workers over halves of the starts: the same verdicts and lengths, and the
    same paths to rounding (a batch's matrix products round by its size: ~1e-16 here)."""
    model = models["task"]
    one = model.simulate(policies["task"], starts[:9], record=True)
    two = model.parallel(2).simulate(policies["task"], starts[:9], record=True)
    assert model.parallel(2).gain == model.gain and model.n_jobs == 1
    np.testing.assert_array_equal(two.verdicts, one.verdicts)
    np.testing.assert_array_equal(two.steps, one.steps)
    np.testing.assert_array_equal(two.starts, one.starts)
    for a, b in zip(two.paths, one.paths, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    for a, b in zip(two.configurations, one.configurations, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    with pytest.raises(InvalidInputError, match="n_jobs"):
        model.parallel(0)


def test_region_draws_on_processes_equal_one_by_one(worlds):
    """``random_starts(rng, n, n_jobs=2)``: the starts of ``random_start`` called n times, and the generator
    left where those calls leave it (so the draws after are the same too)."""
    world = worlds["task"]
    one, two = np.random.default_rng(3), np.random.default_rng(3)
    expected = np.array([world.random_start(one) for _ in range(5)])
    got = world.random_starts(two, 5, n_jobs=2)
    np.testing.assert_array_equal(got, expected)
    assert two.bit_generator.state == one.bit_generator.state
    np.testing.assert_array_equal(world.random_starts(two, 1), [world.random_start(one)])
    assert world.random_starts(two, 0, n_jobs=2).shape == (0, 7)

"""The Panda teacher, rollouts and world: demonstrations checked independently in a fresh simulation."""

from __future__ import annotations

import os
from types import SimpleNamespace

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; must precede the first MuJoCo import

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from models.errors import InfeasibleError, InvalidInputError  # noqa: E402
from models.poe import LinearTracker  # noqa: E402
from robot.panda.collision import CUP  # noqa: E402
from robot.panda.feasibility import infeasibility  # noqa: E402
from robot.panda.kinematics import frame_pose, solve_cup_ik, symbolic_fk, tilt  # noqa: E402
from robot.panda.model import HAND_FRAME, load_panda  # noqa: E402
from robot.panda.rollout import rollout, rollouts, scene_for, success_rate  # noqa: E402
from robot.panda.scene import build_scene, contacts, set_configuration  # noqa: E402
from robot.panda.teacher import choose_side, goal_configuration, pre_insertion_point  # noqa: E402
from robot.panda.world import PandaWorld, render_queries  # noqa: E402

from _panda_reference import TWO_SIDED_TOL, CoalReference  # noqa: E402


@pytest.fixture(scope="module")
def world(task):
    return PandaWorld(task, seed=0)


@pytest.fixture(scope="module")
def fresh(task, panda):
    """An independent MuJoCo model of the task (not the cached one) with the same physics step."""
    return build_scene(panda, task, timestep=scene_for(task).opt.timestep)


def cup_tilts_and_positions(model, states):
    """Cup tilt and centre of every configuration, set one by one in a fresh MjData; also their contacts."""
    data = mujoco.MjData(model)
    cup = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, CUP)
    tilts, positions, touching = [], [], []
    for q in states:
        set_configuration(model, data, q)
        tilts.append(float(tilt(data.xmat[cup].reshape(3, 3))))
        positions.append(data.xpos[cup].copy())
        touching += contacts(model, data)
    return np.array(tilts), np.array(positions), touching


def replay(model, task, start, actions):
    """Open-loop replay of the recorded commands: servo target ``q_t + dt u_t``, contacts after every step."""
    data = mujoco.MjData(model)
    set_configuration(model, data, start)
    n = round(task.dt / model.opt.timestep)
    states, touching = [data.qpos.copy()], []
    for u in actions:
        data.ctrl[:] = data.qpos + task.dt * u
        for _ in range(n):
            mujoco.mj_step(model, data)
            touching += contacts(model, data)
        states.append(data.qpos.copy())
    return np.array(states), touching


def starts_by_side(task):
    out = {}
    for q in task.starts:
        out.setdefault(choose_side(task, task.cup_pose(q)[0]), q)
    return out


# ----------------------------------------------------------------------------- the teacher


def test_every_open_side_has_a_start(task):
    assert set(starts_by_side(task)) == set(task.box.open_sides)


@pytest.mark.parametrize("side", ["-x", "-y"])
def test_demonstration_enters_its_side_without_contact_upright(task, world, fresh, side):
    start = starts_by_side(task)[side]
    demo = world.demonstrate(start)
    assert demo.info["side"] == side and demo.reached and demo.dt == task.dt
    np.testing.assert_array_equal(demo.states[0], start)
    assert demo.states.shape == demo.actions.shape and demo.states.shape[1] == 7
    final = np.array(demo.info["final_state"])

    # 1. the recorded states (and the final one) set one by one in a fresh MjData
    tilts, cups, touching = cup_tilts_and_positions(fresh, np.vstack([demo.states, final]))
    assert touching == []
    assert tilts.max() <= task.tolerances.tilt
    assert np.linalg.norm(cups[-1] - task.target.position) <= task.tolerances.position
    box, half = task.box, task.box.inner_size / 2
    local = box.to_local(cups)
    inside = np.all(np.abs(local) <= half - [task.cup.radius, task.cup.radius, task.cup.height / 2], axis=1)
    assert inside[-1]
    # the cup entered through `side`: just before it was first inside, it was beyond that face only
    first = int(np.argmax(inside))
    axis, sign = "xyz".index(side[1]), (1.0 if side[0] == "+" else -1.0)
    before = local[first - 1]
    assert sign * before[axis] > half[axis] - task.cup.radius - 0.03
    others = [a for a in range(3) if a != axis]
    assert np.all(np.abs(before[others]) < half[others])

    # 2. the recorded commands replayed through the physics: the same states, no contact at any step
    states, touching = replay(fresh, task, start, demo.actions)
    assert touching == []
    np.testing.assert_allclose(states[:-1], demo.states, atol=1e-6)
    np.testing.assert_allclose(states[-1], final, atol=1e-6)


def test_demonstration_from_a_held_out_start(task, world, fresh):
    start = world.held_out_starts()[0]
    demo = world.demonstrate(start)
    tilts, cups, touching = cup_tilts_and_positions(fresh, demo.states)
    assert touching == [] and tilts.max() <= task.tolerances.tilt and demo.reached


def test_planned_path_respects_the_speed_profile(task, world):
    path = world.teacher.plan(task.starts[3])
    np.testing.assert_array_equal(path.at(0.0), task.starts[3])
    np.testing.assert_allclose(path.at(path.duration + 1.0), world.teacher.goal, atol=1e-12)
    h = 1e-3
    t = np.arange(0.0, path.duration, h)
    speed = np.abs(np.diff(path.at(t), axis=0)).max(axis=1) / h  # finite differences
    assert speed.max() <= world.teacher.speed * (1 + 1e-6)
    assert speed.max() >= 0.95 * world.teacher.speed  # it does cruise
    s_dot = np.diff(path.arc_at(t)) / h  # the path speed ṡ: trapezoidal, rises and falls at accel
    assert np.abs(np.diff(s_dot)).max() / h <= world.teacher.accel * (1 + 1e-3)
    assert path.arc_at(path.duration) == pytest.approx(path.length)
    # the knots are upright
    tilts = np.array([tilt(task.cup_pose(q)[1]) for q in path.knots])
    assert tilts.max() <= task.tolerances.tilt / 2


def test_goal_configuration_by_ik_when_the_task_has_none(task):
    from robot.panda.teacher import goal_configuration
    from robot.panda.task_file import parse_task

    data = task.to_dict()
    del data["target"]["configuration"]
    other = parse_task(data, "no-goal-configuration")
    q = goal_configuration(other)
    assert np.linalg.norm(other.cup_pose(q)[0] - other.target.position) < 1e-3
    assert infeasibility(other, q) is None
    # the demonstrations' posture family: the file's hand-checked goal (measured: within 0.014 rad)
    assert np.abs(q - task.target.configuration).max() < 0.05


def test_goal_configuration_of_a_raised_target_keeps_the_posture_family(task):
    """4 cm higher: IPOPT from the start with the nearest cup alone swung joint 1 to 2.43 rad (measured)."""
    from robot.panda.teacher import goal_configuration
    from robot.panda.task_file import parse_task

    data = task.to_dict()
    del data["target"]["configuration"]
    data["target"]["position"] = [0.6, 0.0, 0.395]
    other = parse_task(data, "raised-target")
    q = goal_configuration(other)
    assert np.linalg.norm(other.cup_pose(q)[0] - other.target.position) < 1e-3
    assert infeasibility(other, q) is None
    assert np.abs(q - task.target.configuration).max() < 0.5


def test_pre_insertion_point_is_outside_the_box(task):
    for side in task.box.open_sides:
        local = task.box.to_local(pre_insertion_point(task, side))
        axis = "xyz".index(side[1])
        assert abs(local[axis]) > task.box.inner_size[axis] / 2 + task.cup.radius


def test_start_in_collision_is_rejected(task, panda, world):
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    top = next(w for w in task.box.walls() if w.name == "box_top")
    res = solve_cup_ik(fk, top.position + [0.0, -0.05, 0.0], world.teacher.goal, panda.lower, panda.upper)
    assert res.success  # the upright cup inside the top plate
    with pytest.raises(InfeasibleError, match=r"is infeasible: \w+ is in collision with box_top \(signed distance -"):
        world.demonstrate(res.q)


def test_infeasible_starts_name_the_problem(task, world):
    q = np.array(task.starts[0])
    with pytest.raises(InfeasibleError, match=r"panda_joint4 = 0\.1000 rad is outside its limits"):
        world.demonstrate(np.where(np.arange(7) == 3, 0.1, q))
    with pytest.raises(InfeasibleError, match=r"the cup is not upright \(tilt 0\.[0-9]+ rad > tolerance 0\.15 rad\)"):
        world.demonstrate(q + np.array([0, 0, 0, 0, 0, 0, 0.4]))


# ----------------------------------------------------------------------------- the world


def test_held_out_starts_are_feasible(task, panda, world):
    starts = world.held_out_starts()
    assert starts.shape == (task.held_out_n, 7) and task.held_out_n >= 50
    assert world.held_out_starts() is starts  # cached in memory, deterministic
    ref = CoalReference(panda, task)  # shares no code with the world's CollisionWorld
    margin = task.tolerances.collision_margin
    for q in starts:
        assert np.all(q >= task.low) and np.all(q <= task.high)
        assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
        assert ref.min_distance(q, world.collision.pairs) >= margin - TWO_SIDED_TOL
        assert tilt(frame_pose(panda, q, HAND_FRAME, task.cup.placement)[1]) <= task.tolerances.tilt
        assert world.feasibility_margin(q) >= 0
    # in the region of interest (cup pose by pinocchio, independent of the sampler's CasADi FK)
    for q in starts:
        p, R = frame_pose(panda, q, HAND_FRAME, task.cup.placement)
        assert task.region_of_interest.contains(np.r_[p, np.arctan2(R[1, 0], R[0, 0])][None], tol=1e-3)[0]
    # not a copy of the initial starts
    gap = np.linalg.norm(starts[:, None] - world.initial_starts()[None], axis=2).min()
    assert gap > 0.05


def test_feasibility_margin_signs(task, world):
    q = np.array(task.starts[0])
    assert world.feasibility_margin(q) > 0
    assert world.feasibility_margin(np.where(np.arange(7) == 3, 0.1, q)) < 0  # outside the limits
    assert world.feasibility_margin(q + [0, 0, 0, 0, 0, 0, 0.4]) < 0  # tilted


def test_random_start_is_feasible_and_seeded(task, panda, world):
    ref = CoalReference(panda, task)
    a = [world.random_start(np.random.default_rng(s)) for s in range(3)]
    b = world.random_start(np.random.default_rng(0))
    np.testing.assert_array_equal(a[0], b)
    assert not np.allclose(a[0], a[1])
    for q in a:
        assert np.all(q >= task.low) and np.all(q <= task.high)
        assert ref.min_distance(q, world.collision.pairs) >= task.tolerances.collision_margin - TWO_SIDED_TOL
        assert tilt(task.cup_pose(q)[1]) <= task.tolerances.tilt
        assert world.feasibility_margin(q) >= 0


# ----------------------------------------------------------------------------- rollouts


def test_tracker_rollout_from_the_goal_succeeds(task, world):
    tracker = world.stabilizer()  # in the task's policy space (the cup pose here)
    assert isinstance(tracker, LinearTracker)
    goal_q = goal_configuration(task)
    np.testing.assert_allclose(task.cup_pose(goal_q)[0], task.target.position, atol=task.tolerances.position)
    if task.policy_space == "task":
        np.testing.assert_array_equal(tracker.goal, np.r_[task.target.position, task.target.yaw])
    else:
        np.testing.assert_array_equal(tracker.goal, goal_q)
    r = world.rollout(tracker, goal_q)
    assert r.success and r.reached and not r.collided and r.reason == ""
    # from the start of the straight insertion, the tracker pulls the cup in upright
    entry = world.teacher.insertion("-y")[0][0]
    r = world.rollout(tracker, entry)
    assert r.success and len(r.actions) > 5 and r.info["max_tilt"] <= task.tolerances.tilt
    np.testing.assert_array_equal(r.states[0], entry)
    assert len(r.states) == len(r.actions) + 1


def test_rollout_into_the_table_reports_collision(task, panda, world):
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    above = solve_cup_ik(fk, np.array([0.3, 0.0, 0.15]), task.starts[6], task.low, task.high).q
    below = solve_cup_ik(fk, np.array([0.3, 0.0, -0.05]), above, task.low, task.high).q
    assert world.feasibility_margin(above) > 0
    r = rollout(task, LinearTracker(below, task.dt), above, world=world.collision)  # a joint-space policy
    # measured: the cup stays upright on the way down (max tilt 0.031 rad < 0.15) and hits the table
    assert not r.success and r.reason == "collision" and r.collided
    assert r.info["max_tilt"] <= task.tolerances.tilt
    assert ["cup", "table"] in [list(pair) for pair in r.info["contacts"]]


def test_rollout_failure_reasons_and_errors(task, world):
    class Constant:
        def __init__(self, u):
            self.u = np.asarray(u, float)

        def predict(self, X):
            return np.tile(self.u, (len(X), 1))

        def sample(self, X, rng):
            return self.predict(X) + 0.01 * rng.standard_normal(X.shape)

    start = task.starts[0]
    r = rollout(task, Constant(np.zeros(7)), start, max_time=0.5, world=world.collision)
    assert r.reason == "timeout" and len(r.actions) == 10
    r = rollout(task, Constant([np.nan] * 7), start, world=world.collision)
    assert r.reason == "invalid action" and len(r.actions) == 0
    r = rollout(task, Constant([0, 0, 0, 0, 0, 0, 50.0]), start, mode="sample", rng=np.random.default_rng(0),
                world=world.collision)
    assert r.reason == "tilted" and np.all(np.abs(r.actions) <= load_panda().velocity_limit + 1e-12)
    with pytest.raises(InfeasibleError, match="outside its limits"):
        rollout(task, Constant(np.zeros(7)), np.full(7, 5.0))


def test_rollouts_stepped_together_equal_the_rollouts_one_by_one(task, panda, world):
    """The batch (one policy call per period for every running start) changes no rollout: each start's path,
    verdict and length are those of its own rollout, across starts that end at different steps and for
    different reasons."""
    goal_q = goal_configuration(task)
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    above = solve_cup_ik(fk, np.array([0.3, 0.0, 0.15]), task.starts[6], task.low, task.high).q
    below = solve_cup_ik(fk, np.array([0.3, 0.0, -0.05]), above, task.low, task.high).q
    sink = LinearTracker(below, task.dt)

    class Mixed:  # toward the goal from the task's starts, into the table from `above`, NaN from starts[1]
        def predict(self, X):
            U = LinearTracker(goal_q, task.dt).predict(X)
            near_above = np.linalg.norm(X - above, axis=1) < 0.5
            U[near_above] = sink.predict(X[near_above])
            U[np.linalg.norm(X - task.starts[1], axis=1) < 1e-12] = np.nan
            return U

    starts = np.array([world.teacher.insertion("-y")[0][0], above, task.starts[1], task.starts[0], goal_q])
    batch = rollouts(task, Mixed(), starts, max_time=3.0, world=world.collision)
    alone = [rollout(task, Mixed(), s, max_time=3.0, world=world.collision) for s in starts]
    assert len({r.reason for r in batch}) >= 3 and len({len(r.actions) for r in batch}) >= 3
    for b, a in zip(batch, alone):
        assert (b.reason, b.success, b.collided, len(b.actions)) == (a.reason, a.success, a.collided, len(a.actions))
        np.testing.assert_allclose(b.states, a.states, atol=1e-9)
        np.testing.assert_allclose(b.actions, a.actions, atol=1e-9)
    assert success_rate(task, Mixed(), starts, max_time=3.0, world=world.collision) == np.mean([a.success for a in alone])
    with pytest.raises(InvalidInputError, match="non-empty"):
        rollouts(task, Mixed(), np.zeros((0, 7)))


def test_the_held_out_starts_the_package_ships_are_the_ones_used_on_any_machine(task, monkeypatch, tmp_path):
    """The built-in task's held-out starts come from the package's file, not from this machine's IK; a
    shipped file that no longer checks out is ignored with a warning and the starts are generated."""
    from robot.panda import held_out_store as store
    from robot.panda import world as pw

    path = store.packaged_held_out_path(task)
    assert path.is_file(), path
    shipped = np.load(path)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # no disk cache
    monkeypatch.setattr(store, "_MEMORY", {})
    generated = []
    monkeypatch.setattr(pw.PandaWorld, "generate_held_out", lambda self, *a, **k: generated.append(1) or shipped[::-1].copy())
    w = pw.PandaWorld(task)
    np.testing.assert_array_equal(w.held_out_starts(), shipped)
    assert not generated
    bad = tmp_path / "shipped" / path.name
    bad.parent.mkdir()
    np.save(bad, shipped[:3])  # the wrong number of starts
    monkeypatch.setattr(store, "packaged_held_out_path", lambda t: bad)
    monkeypatch.setattr(store, "_MEMORY", {})
    with pytest.warns(UserWarning, match="ignoring invalid held-out cache"):
        got = pw.PandaWorld(task).held_out_starts()
    np.testing.assert_array_equal(got, shipped[::-1])
    assert generated == [1]
    assert store.held_out_cache_path(task).is_file()  # the generated starts were cached on disk


def test_render_queries(world, tmp_path):
    # No skip: CI installs everything (MUJOCO_GL=egl), so a broken renderer must fail here.
    demos = [SimpleNamespace(start=q) for q in world.initial_starts()]
    learner = SimpleNamespace(world=world, demonstrations=demos, demonstrated_from=[world.held_out_starts()[0]])
    paths = render_queries({("active", 0): learner}, tmp_path)
    assert [p.name for p in paths] == ["panda_initial_starts.png", "panda_queries.png"]
    assert all(p.stat().st_size > 1000 for p in paths)

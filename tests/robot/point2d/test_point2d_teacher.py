"""The 2D MuJoCo scene and the simulated teacher (the policy rollouts: test_point2d_rollout.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from models.errors import InfeasibleError, InvalidInputError

from robot.errors import DemonstrationError
from robot.point2d import POINT_RADIUS, PointTeacher, VisibilityPlanner, held_out_starts, build_scene, scene_for
from robot.point2d.task import Point2DTask
from robot.point2d.task_file import parse_task
from robot.tasks import load_task

BUILTIN_2D = ["reach2d", "reach2d_corridor"]


def replay_contacts(task: Point2DTask, start, actions) -> tuple[np.ndarray, bool]:
    """Independent open-loop replay of recorded actions in a fresh MjData."""
    scene = build_scene(task)
    data = mujoco.MjData(scene.model)
    data.qpos[:] = start
    mujoco.mj_forward(scene.model, data)
    touched = data.ncon > 0
    xs = [data.qpos.copy()]
    for u in actions:
        data.ctrl[:] = u
        for _ in range(scene.n_substeps):
            mujoco.mj_step(scene.model, data)
            touched |= data.ncon > 0
        mujoco.mj_forward(scene.model, data)
        touched |= data.ncon > 0
        xs.append(data.qpos.copy())
    return np.array(xs), bool(touched)


# ----------------------------------------------------------------------------- scene


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_scene_structure(name):
    task = load_task(name)
    scene = build_scene(task)
    m = scene.model
    assert (m.nq, m.nv, m.nu) == (2, 2, 2)
    assert m.ngeom == 1 + len(task.obstacles)
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert m.opt.timestep * scene.n_substeps == pytest.approx(task.dt)
    goal = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal")
    np.testing.assert_allclose(m.site_pos[goal][:2], task.goal)
    for j, o in enumerate(task.obstacles):
        g = scene.obstacle_geoms[j]
        np.testing.assert_allclose(m.geom_size[g][:2], o.half_size)  # real, not inflated
        np.testing.assert_allclose(m.geom_pos[g][:2], o.center)
    assert m.geom_size[scene.point_geom][0] == POINT_RADIUS
    assert scene_for(task) is scene_for(load_task(name))  # cached per task


def test_contacts_match_signed_distance():
    """Brute force: MuJoCo reports a contact iff clearance < the point radius."""
    task = load_task("reach2d")
    scene = scene_for(task)
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(3000, 2))
    c = task.clearance(X)
    X = X[np.abs(c - POINT_RADIUS) > 1e-6]
    data = mujoco.MjData(scene.model)
    got = []
    for x in X:
        data.qpos[:] = x
        mujoco.mj_forward(scene.model, data)
        got.append(scene.in_contact(data))
    np.testing.assert_array_equal(got, task.clearance(X) < POINT_RADIUS)
    assert 0 < np.sum(got) < len(X)


def test_velocity_actuator_tracks_command(free_task):
    scene = scene_for(free_task)
    data = scene.make_data(np.array([-0.5, -0.5]))
    u = np.array([0.4, -0.2])
    x0 = data.qpos.copy()
    for _ in range(20):
        x, contact = scene.step(data, u)
        assert not contact
    np.testing.assert_allclose(data.qvel, u, atol=1e-6)
    # displacement u T, minus the first-order lag u * tau with tau = m / kv = 0.01 s
    np.testing.assert_allclose(x - x0, u * (20 * free_task.dt - 0.01), atol=2e-3)


# ----------------------------------------------------------------------------- planner


def grid_shortest_paths(task, margin, starts, h=0.01):
    """Brute force: Dijkstra on a 16-connected grid of the free set (nearly an upper bound).

    The free set is the planner's: outside every rectangle inflated by ``margin``
    (a box, whose corners are square; the Euclidean ``clearance >= margin`` set has
    rounded corners and admits paths up to ~(2 - π/2)·margin shorter per corner).
    """
    inflated = [o.inflated(margin) for o in task.obstacles]
    g = np.arange(task.region.low[0], task.region.high[0] + h / 2, h)
    n = len(g)
    G = np.stack(np.meshgrid(g, g, indexing="ij"), -1)
    moves = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]
    rows, cols, weights = [], [], []
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    for di, dj in moves:
        ok = (ii + di < n) & (jj + dj >= 0) & (jj + dj < n)
        a = np.stack([ii[ok], jj[ok]], 1)
        b = a + [di, dj]
        pa, pb = G[a[:, 0], a[:, 1]], G[b[:, 0], b[:, 1]]
        free = np.ones(len(a), dtype=bool)
        for t in np.linspace(0.0, 1.0, 9):  # the edge is checked at 9 points
            p = (1 - t) * pa + t * pb
            for box in inflated:
                free &= box.signed_distance(p) >= -1e-12
        rows.append(a[free, 0] * n + a[free, 1])
        cols.append(b[free, 0] * n + b[free, 1])
        weights.append(np.full(free.sum(), h * math.hypot(di, dj)))
    graph = csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n * n, n * n))

    def idx(p):
        i, j = np.round((np.asarray(p) - task.region.low) / h).astype(int)
        return i * n + j

    dist = dijkstra(graph, directed=False, indices=idx(task.goal))
    return [float(dist[idx(s)]) for s in starts]


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_planner_is_shortest_and_collision_free(name):
    task = load_task(name)
    margin = task.teacher.margin
    planner = VisibilityPlanner(task, margin)
    starts = np.round(np.vstack([task.starts, held_out_starts(task)[:10]]), 2)  # on the grid
    grids = grid_shortest_paths(task, margin, starts)
    for start, grid in zip(starts, grids):
        path = planner.plan(start)
        np.testing.assert_allclose(path[0], start)
        np.testing.assert_allclose(path[-1], task.goal)
        t = np.linspace(0, 1, 400)[:, None]
        pts = np.concatenate([(1 - t) * a + t * b for a, b in zip(path[:-1], path[1:])])
        assert np.all(task.clearance(pts) >= margin - 1e-9)
        assert np.all(task.region.contains(pts))
        length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
        # 16-connected grids overestimate Euclidean lengths by at most 1/cos(13.3 deg) - 1 = 2.8 %
        assert grid / 1.028 - 0.02 <= length <= grid + 1e-3


def test_planner_straight_line_without_obstacles(free_task):
    path = VisibilityPlanner(free_task, 0.05).plan(np.array([-0.9, 0.3]))
    np.testing.assert_allclose(path, [[-0.9, 0.3], free_task.goal])


def test_planner_no_path_from_enclosed_pocket():
    d = {
        "kind": "point2d", "dt": 0.05,
        "region": {"low": [-1.0, -1.0], "high": [1.0, 1.0]},
        "goal": {"position": [0.8, 0.0], "tolerance": 0.05},
        # a wall across the whole region
        "obstacles": [{"center": [0.0, 0.0], "half_size": [0.1, 1.2]}],
        "demonstrations": {"starts": [[-0.8, 0.0]]},
    }
    task = parse_task(d, "wall")
    teacher = PointTeacher(task)
    assert not teacher.planner.has_path(np.array([-0.8, 0.0]))
    with pytest.raises(InfeasibleError, match=r"no collision-free path from \[-0.8, 0.0\]"):
        teacher.demonstrate(np.array([-0.8, 0.0]))


# ----------------------------------------------------------------------------- teacher


def check_demo(task, demo, start):
    states, actions = demo.states, demo.actions
    np.testing.assert_allclose(states[0], start)
    assert demo.reached and demo.dt == task.dt
    assert states.shape == actions.shape and states.shape[1] == 2
    final = np.array(demo.info["final_state"])
    assert task.reached(final) and task.reached(states[-1])
    # independently of the teacher: every state clear of every obstacle
    assert np.all(task.signed_distance(np.vstack([states, final])) > POINT_RADIUS)
    assert np.all(task.region.contains(states))
    # and no contact when the recorded actions are replayed in a fresh simulation
    xs, touched = replay_contacts(task, start, actions)
    assert not touched
    np.testing.assert_allclose(xs[:-1], states, atol=1e-9)
    np.testing.assert_allclose(xs[-1], final, atol=1e-9)


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_demos_from_task_and_held_out_starts(name):
    task = load_task(name)
    teacher = PointTeacher(task)
    starts = np.vstack([task.starts, held_out_starts(task)])
    for s in starts:
        demo = teacher.demonstrate(s)
        check_demo(task, demo, s)
        speeds = np.linalg.norm(demo.actions, axis=1)
        assert np.all(speeds <= task.teacher.speed + 1e-9)
        assert speeds[-1] < 0.5 * task.teacher.speed  # slows down at the goal
        # x_{t+1} - x_t = u_t dt up to the first-order lag of the velocity servo:
        # |dx - u_t dt| <= tau |u_t - v_t| with tau = m / kv = 0.01 s and v_t ~ u_{t-1}
        dx = np.diff(np.vstack([demo.states, demo.info["final_state"]]), axis=0)
        du = np.diff(np.vstack([np.zeros(2), demo.actions]), axis=0)
        assert np.all(np.linalg.norm(dx - demo.actions * task.dt, axis=1)
                      <= 0.01 * np.linalg.norm(du, axis=1) + 1e-4)


def test_initial_demos_do_not_cover_the_region():
    task = load_task("reach2d")
    teacher = PointTeacher(task)
    demo_states = np.vstack([teacher.demonstrate(s).states for s in task.starts])
    X = task.sample_free(2000, np.random.default_rng(0))
    d = np.min(np.linalg.norm(X[:, None] - demo_states[None], axis=2), axis=1)
    assert np.mean(d > 0.25) > 0.3


def test_start_within_margin_escapes_and_succeeds():
    task = load_task("reach2d")
    o = task.obstacles[0]
    start = np.array([o.center[0] - o.half_size[0] - 0.03, o.center[1]])  # clearance 0.03
    assert POINT_RADIUS < task.clearance(start) < task.teacher.margin
    demo = PointTeacher(task).demonstrate(start)
    check_demo(task, demo, start)
    assert demo.info["waypoints"][1][0] < start[0]  # first leaves the margin band


@pytest.mark.parametrize(
    "start,message",
    [
        ([-0.3, 0.45], r"start \[-0.3, 0.45\] is inside obstacles\[0\]"),
        ([-0.195, 0.45], r"in contact with obstacles\[0\]"),
        ([1.2, 0.0], r"start \[1.2, 0.0\] is outside the region"),
    ],
)
def test_infeasible_start_raises_clear_error(start, message):
    with pytest.raises(InfeasibleError, match=message):
        PointTeacher(load_task("reach2d")).demonstrate(np.array(start))


def test_bad_start_shape():
    with pytest.raises(InvalidInputError, match="finite"):
        PointTeacher(load_task("reach2d")).demonstrate(np.array([0.0, np.nan]))


def test_demo_touching_an_obstacle_is_rejected():
    """With no margin the path hugs the obstacles, so the sphere touches them."""
    task = load_task("reach2d")
    with pytest.raises(DemonstrationError, match="touched an obstacle in MuJoCo"):
        PointTeacher(task, margin=0.0).demonstrate(task.starts[0])


def test_noise_seeds():
    task = load_task("reach2d")
    s = task.starts[1]
    a = PointTeacher(task, noise=0.1, seed=1).demonstrate(s)
    b = PointTeacher(task, noise=0.1, seed=1).demonstrate(s)
    c = PointTeacher(task, noise=0.1, seed=2).demonstrate(s)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.states.shape != c.states.shape or not np.allclose(a.states, c.states)
    clean = PointTeacher(task).demonstrate(s)
    assert not np.allclose(a.actions[:10], clean.actions[:10])
    for d in (a, c):
        check_demo(task, d, s)
    # two calls on one teacher draw fresh noise
    t = PointTeacher(task, noise=0.1, seed=1)
    first, second = t.demonstrate(s), t.demonstrate(s)
    np.testing.assert_array_equal(first.actions, a.actions)
    assert not np.array_equal(first.actions[:5], second.actions[:5])


def test_noisy_demos_from_held_out_starts_stay_clear():
    task = load_task("reach2d")
    teacher = PointTeacher(task, noise=0.05, seed=0)
    for s in held_out_starts(task)[:20]:
        check_demo(task, teacher.demonstrate(s), s)


def test_demonstration_serialises():
    task = load_task("reach2d")
    d = PointTeacher(task).demonstrate(task.starts[0]).to_dict()
    import json

    assert json.loads(json.dumps(d))["reached"] is True


# ----------------------------------------------------------------------------- rollouts



"""The MuJoCo scene: same kinematics as pinocchio, contacts agree with FCL, tracking, rendering."""

from __future__ import annotations

import numpy as np
import pytest

from robot.panda import CollisionWorld, frame_pose
from robot.panda.collision import CUP
from robot.panda.scene import build_scene, contacts, render_configurations, set_configuration

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def model(panda, task):
    return build_scene(panda, task)


def test_scene_layout(model, task):
    assert model.nq == model.nv == model.nu == 7
    geoms = {model.geom(i).name for i in range(model.ngeom)}
    assert {o.name for o in task.all_obstacles()} | {CUP, "panda_link5", "panda_hand"} <= geoms
    assert all(model.body_gravcomp[model.body(n).id] == 1.0 for n in ("panda_link3", "panda_hand", CUP))


def test_kinematics_match_pinocchio(model, panda, task):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(panda.lower, panda.upper)
        set_configuration(model, data, q)
        for frame in ("panda_link4", "panda_hand", "panda_leftfinger", "panda_rightfinger"):
            p, R = frame_pose(panda, q, frame)
            bid = model.body(frame).id
            np.testing.assert_allclose(data.xpos[bid], p, atol=1e-9)
            np.testing.assert_allclose(data.xmat[bid].reshape(3, 3), R, atol=1e-9)
        p, R = task.cup_pose(q)
        np.testing.assert_allclose(data.xpos[model.body(CUP).id], p, atol=1e-9)
        np.testing.assert_allclose(data.xmat[model.body(CUP).id].reshape(3, 3), R, atol=1e-9)


def test_starts_and_goal_have_no_contacts(model, task):
    data = mujoco.MjData(model)
    for q in [*task.starts, task.target.configuration]:
        set_configuration(model, data, q)
        assert contacts(model, data) == []


def test_fcl_and_mujoco_agree_on_collisions(model, panda, task):
    """FCL convex hulls vs MuJoCo (also convex hulls of the meshes), at random configurations."""
    world = CollisionWorld(panda, task)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    agree, n_collide = 0, 0
    n = 150
    for _ in range(n):
        q = rng.uniform(panda.lower, panda.upper)
        set_configuration(model, data, q)
        found = contacts(model, data)
        free = world.is_collision_free(q)
        agree += free == (not found)
        n_collide += not free
        if found and not free:
            bodies = {model.body(model.geom_bodyid[model.geom(g).id]).name for pair in found for g in pair}
            a, b, _ = world.closest_pair(q)
            assert a in bodies or b in bodies or b in {g for pair in found for g in pair}
    assert n_collide > 10  # the sample exercises both outcomes
    assert agree >= 0.95 * n


def test_contact_reported_against_an_obstacle(model, task):
    data = mujoco.MjData(model)
    q = np.array([1.57, 1.7, 0.0, -0.1, 0.0, 1.0, 0.0])  # stretched sideways down into the table
    set_configuration(model, data, q)
    found = contacts(model, data)
    assert found and any("table" in pair for pair in found)


def test_position_actuators_track(model, task):
    data = mujoco.MjData(model)
    set_configuration(model, data, task.starts[0])
    for _ in range(250):  # hold 0.5 s
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, task.starts[0], atol=1e-6)
    data.ctrl[:] = task.starts[1]
    for _ in range(500):  # 1 s after a step command
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, task.starts[1], atol=1e-4)


def test_render_writes_a_png(model, task, tmp_path):
    try:
        with mujoco.Renderer(model, height=32, width=32):
            pass
    except Exception as exc:  # no EGL / OpenGL on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    path = render_configurations(model, task.starts[:2], tmp_path / "fig" / "starts.png", width=160, height=120)
    assert path.is_file() and path.stat().st_size > 1000
    overlay = render_configurations(model, task.starts[:2], tmp_path / "overlay.png", mode="overlay",
                                    width=160, height=120)
    assert overlay.stat().st_size > 1000

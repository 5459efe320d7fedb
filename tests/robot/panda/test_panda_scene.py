"""The MuJoCo scene: same kinematics as pinocchio, contacts agree with FCL, tracking, rendering."""

from __future__ import annotations

import numpy as np
import pytest

from robot.panda import CollisionWorld, frame_pose
from robot.panda.collision import CUP
from robot.panda.scene import build_scene, contacts, render_configurations, set_configuration

from _panda_reference import MARGIN_TOL, CoalReference, mujoco_contact_distances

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


def test_fcl_and_mujoco_contact_distances_agree_within_the_margin(panda, task):
    """MuJoCo's contact distances (geom margin = the task's 1 cm clearance) against FCL, pair by pair.

    Both use the convex hulls of the same link meshes, so where both sides are single
    shapes the distances must agree both ways, and every pair FCL puts closer than the
    margin must be a MuJoCo contact (and vice versa). Fingers: MuJoCo has the four
    boxes, FCL their union's hull, whose distance can only be smaller.
    """
    model = build_scene(panda, task)  # its own: the geom margins are changed below
    world = CollisionWorld(panda, task)
    ref = CoalReference(panda, task)
    data = mujoco.MjData(model)
    margin = task.tolerances.collision_margin
    rng = np.random.default_rng(1)
    errors, n_near = [], 0
    for _ in range(300):
        q = rng.uniform(panda.lower, panda.upper)
        mj = mujoco_contact_distances(model, data, q, margin)
        d = world.distances(q)
        for k, (a, b) in enumerate(world.pairs):
            key = frozenset((a, b))
            if ref.single_shape(a) and ref.single_shape(b):
                if key in mj:
                    errors.append(mj[key] - d[k])
                    n_near += 0 <= mj[key] < margin
                else:  # not reported: FCL must not put the pair inside the margin either
                    assert d[k] >= margin - MARGIN_TOL, (a, b, d[k])
            elif key in mj:
                assert mj[key] >= d[k] - 1e-6
    errors = np.array(errors)
    assert errors.size > 100 and n_near > 20  # contacts inside the margin, not only penetrations
    assert np.max(np.abs(errors)) <= MARGIN_TOL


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
    # No skip: CI installs everything (MUJOCO_GL=egl), so a broken renderer must fail here.
    path = render_configurations(model, task.starts[:2], tmp_path / "fig" / "starts.png", width=160, height=120)
    assert path.is_file() and path.stat().st_size > 1000
    overlay = render_configurations(model, task.starts[:2], tmp_path / "overlay.png", mode="overlay",
                                    width=160, height=120)
    assert overlay.stat().st_size > 1000


def test_a_recorded_panda_demonstration_in_collision_is_refused_naming_the_row(task, tmp_path):
    """Recorded joint-space files are checked against the FCL world like the 2D ones against the rectangles."""
    from robot.errors import DemonstrationFileError
    from robot.session.demo_bytes import npz_bytes
    from robot.session.demo_files import DemonstrationReader

    q0 = np.asarray(task.starts[0], dtype=float)
    deep = np.array([0.0, 1.7, 0.0, -0.3, 0.0, 1.0, 0.7])  # the hand 12 cm into the table
    from robot.panda.world import PandaWorld

    clearance = PandaWorld.state_clearance(task, np.vstack([q0, deep]))
    assert clearance[0] > 0 and clearance[1] == pytest.approx(-0.1193, abs=1e-3)
    states = np.vstack([q0, q0 + 0.01, deep])
    (tmp_path / "arm.npz").write_bytes(npz_bytes(states, np.zeros((3, 7))))
    with pytest.raises(DemonstrationFileError, match=r"arm.npz: row 2: .*inside an obstacle \(signed distance -0.119"):
        DemonstrationReader(task).read(tmp_path / "arm.npz")
    (tmp_path / "ok.npz").write_bytes(npz_bytes(states[:2], np.zeros((2, 7))))
    assert DemonstrationReader(task).read(tmp_path / "ok.npz").demonstration.states.shape == (2, 7)
    fast = np.zeros((2, 7))
    fast[1, 5] = -3.0  # joint 6's velocity limit is 2.61 rad/s
    (tmp_path / "fast.npz").write_bytes(npz_bytes(states[:2], fast))
    with pytest.raises(DemonstrationFileError, match=r"fast.npz: row 1: action u5 = -3 exceeds the limit 2.61 of "
                       r"the Panda's joint velocity limits \(robot/panda/model.py, from its URDF\); the largest "
                       r"\|u_i\| of the file is 3, .*: they are the robot's, not a task setting"):
        DemonstrationReader(task).read(tmp_path / "fast.npz")

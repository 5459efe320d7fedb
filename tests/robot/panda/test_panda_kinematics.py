"""Symbolic Panda kinematics against pinocchio, and the tilt measure against its definition."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from models.errors import InvalidInputError
from robot.panda import HAND_FRAME, frame_pose, load_panda, symbolic_fk, tilt, tilt_versine


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.stack([pin.exp3(rng.normal(size=3) * 1.2) for _ in range(n)])


def test_load_panda_is_reduced_and_cached(panda):
    assert panda.nq == 7 and panda.model.nv == 7
    assert load_panda() is panda
    assert panda.urdf_path.is_file() and panda.srdf_path.is_file()
    assert np.all(panda.lower < panda.upper)
    assert not panda.lower.flags.writeable
    assert panda.model.frames[panda.hand_frame_id].name == HAND_FRAME


@pytest.mark.parametrize("frame", ["panda_link5", HAND_FRAME, "panda_hand_tcp", "panda_leftfinger"])
def test_symbolic_fk_matches_pinocchio(panda, frame):
    fk = symbolic_fk(panda, frame)
    data = panda.create_data()
    fid = panda.frame_id(frame)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(panda.lower, panda.upper)
        pin.framesForwardKinematics(panda.model, data, q)
        p, R = fk(q)
        np.testing.assert_allclose(np.array(p).ravel(), data.oMf[fid].translation, atol=1e-12)
        np.testing.assert_allclose(np.array(R), data.oMf[fid].rotation, atol=1e-12)


def test_symbolic_fk_with_offset_matches_composed_placement(panda):
    offset = pin.SE3(pin.exp3(np.array([0.3, -1.0, 0.2])), np.array([0.01, -0.02, 0.105]))
    fk = symbolic_fk(panda, HAND_FRAME, offset)
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(panda.lower, panda.upper)
        p_ref, R_ref = frame_pose(panda, q, HAND_FRAME)
        p, R = fk(q)
        np.testing.assert_allclose(np.array(p).ravel(), p_ref + R_ref @ offset.translation, atol=1e-12)
        np.testing.assert_allclose(np.array(R), R_ref @ offset.rotation, atol=1e-12)


def test_symbolic_fk_rejects_unknown_frame(panda):
    with pytest.raises(InvalidInputError, match="no_such_frame"):
        symbolic_fk(panda, "no_such_frame")


def test_tilt_is_the_angle_to_vertical():
    rng = np.random.default_rng(2)
    R = _random_rotations(rng, 200)
    expected = np.arccos(np.clip(R[:, :, 2] @ np.array([0.0, 0.0, 1.0]), -1.0, 1.0))
    np.testing.assert_allclose(tilt(R), expected, atol=1e-7)  # batched numpy
    assert tilt(np.eye(3)) == 0.0
    flipped = np.diag([1.0, -1.0, -1.0])
    assert tilt(flipped) == pytest.approx(np.pi)
    # yaw about the vertical does not change it
    Rz = pin.exp3(np.array([0.0, 0.0, 0.7]))
    np.testing.assert_allclose(tilt(Rz @ R[0]), tilt(R[0]), atol=1e-12)


def test_tilt_casadi_matches_numpy():
    Rs = ca.SX.sym("R", 3, 3)
    f = ca.Function("tilt", [Rs], [tilt(Rs), tilt_versine(Rs)])
    rng = np.random.default_rng(3)
    for R in _random_rotations(rng, 50):
        th, ver = f(R)
        assert float(th) == pytest.approx(float(tilt(R)), abs=1e-14)
        assert float(ver) == pytest.approx(1.0 - np.cos(tilt(R)), abs=1e-12)
    assert float(tilt(ca.DM(np.eye(3)))) == 0.0


def test_tilt_rejects_non_rotation_shapes():
    with pytest.raises(InvalidInputError, match="rotation"):
        tilt(np.zeros((3, 2)))

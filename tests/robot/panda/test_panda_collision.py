"""Signed distances of the Panda + cup against the task's obstacles: values, Jacobian, callback."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from robot.panda import CollisionCallback, CollisionWorld, frame_pose
from robot.panda.collision import CUP, srdf_disabled_pairs

from _panda_reference import TWO_SIDED_TOL, CoalReference


@pytest.fixture(scope="module")
def world(panda, task):
    return CollisionWorld(panda, task)


def _separated_configurations(world, panda, n, clearance, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(panda.lower, panda.upper)
        if world.min_distance(q) > clearance:
            out.append(q)
    return out


def test_pairs_cover_obstacles_and_respect_the_srdf(world, panda, task):
    names = [o.name for o in task.all_obstacles()]
    assert {"box_top", "box_bottom", "table", "post"} <= set(names)
    moving = [b.name for b in world.bodies if b.joint > 0]
    for body in moving:
        for obstacle in names:
            assert (body, obstacle) in world.pairs
    assert all(a != "panda_link0" for a, b in world.pairs if b in names)  # fixed base: constant distance
    disabled = srdf_disabled_pairs(str(panda.srdf_path))
    joint = {b.name: b.joint for b in world.bodies}
    for a, b in world.pairs:
        if b in names:
            continue
        assert frozenset((a, b)) not in disabled
        assert joint[a] != joint[b]
    assert (CUP, "panda_link5") in world.pairs and ("panda_link1", "panda_link5") in world.pairs
    assert len(set(world.pairs)) == world.n_pairs


def test_cup_to_table_distance_is_its_height_above_the_table(world, task):
    k = world.pairs.index((CUP, "table"))
    table_top = task.obstacles[0].position[2] + task.obstacles[0].size[2] / 2
    for q in task.starts:  # the cup is upright there (tilt <= 1.1e-3 rad)
        p, _ = task.cup_pose(q)
        expected = p[2] - task.cup.height / 2 - table_top
        assert world.distances(q)[k] == pytest.approx(expected, abs=task.cup.radius * 2e-3 + 1e-5)


def test_distance_is_bounded_by_the_hull_vertices(world, panda, task):
    """d(link, box) <= min over the link's mesh vertices of their exact distance to the box."""
    import pinocchio as pin

    obstacles = {o.name: o for o in task.all_obstacles()}
    data, gdata = panda.create_data(), panda.create_collision_data()
    for q in _separated_configurations(world, panda, 3, 0.0, seed=4):
        pin.forwardKinematics(panda.model, data, q)
        pin.updateGeometryPlacements(panda.model, data, panda.collision_model, gdata)
        d = world.distances(q)
        for g, M in zip(panda.collision_model.geometryObjects, gdata.oMg):
            if not hasattr(g.geometry, "vertices"):
                continue
            link = panda.model.frames[g.parentFrame].name
            verts = np.array(g.geometry.vertices()) @ M.rotation.T + M.translation
            for name, box in obstacles.items():
                if (link, name) in world.pairs:
                    bound = box.signed_distance(verts).min()
                    assert d[world.pairs.index((link, name))] <= bound + 1e-4


def test_distances_equal_coal_on_pinocchio_geometry(world, panda, task):
    """Every pair against an independent reference (coal on pinocchio's placed geometry), both signs.

    Two-sided where both sides are single convex shapes (links, cup, obstacles): a bias
    either way fails. A finger is four boxes in the reference and their union's hull in
    the world, whose distance can only be smaller.
    """
    ref = CoalReference(panda, task)
    rng = np.random.default_rng(11)
    single = np.array([ref.single_shape(a) and ref.single_shape(b) for a, b in world.pairs])
    errors, finger_gaps, n_penetrating = [], [], 0
    for _ in range(30):
        q = rng.uniform(panda.lower, panda.upper)
        d, r = world.distances(q), ref.distances(q, world.pairs)
        errors.append((d - r)[single])
        finger_gaps.append((r - d)[~single])
        n_penetrating += int(np.sum(r[single] < 0))
    errors, finger_gaps = np.concatenate(errors), np.concatenate(finger_gaps)
    assert errors.size > 1000 and n_penetrating >= 10  # both signs of the distance are exercised
    assert np.max(np.abs(errors)) <= TWO_SIDED_TOL
    assert np.min(finger_gaps) >= -TWO_SIDED_TOL


def test_jacobian_matches_central_differences(world, panda):
    """∂d/∂q (math.md §9) vs central differences, on the near pairs of separated configurations.

    GJK answers carry ~5e-5 m of noise and hulls have feature switches, so a
    few rows may disagree; the bulk must agree to a few parts per thousand.
    """
    h = 3e-4
    rel = []
    for q in _separated_configurations(world, panda, 6, 0.01, seed=5):
        d, J = world.distances_and_jacobian(q)
        Jfd = np.column_stack([
            (world.distances(q + h * e) - world.distances(q - h * e)) / (2 * h) for e in np.eye(7)
        ])
        near = d < 0.3
        rel.append(np.linalg.norm(J - Jfd, axis=1)[near] / np.maximum(np.linalg.norm(J, axis=1)[near], 1e-3))
    rel = np.concatenate(rel)
    assert rel.size > 50
    assert np.median(rel) < 1e-4
    assert np.mean(rel < 0.05) > 0.95


def test_jacobian_sign_when_penetrating(world, panda):
    """With d < 0 the normal is flipped: the gradient still points towards separation."""
    rng = np.random.default_rng(6)
    h, checked = 3e-4, 0
    while checked < 5:
        q = rng.uniform(panda.lower, panda.upper)
        d, J = world.distances_and_jacobian(q)
        pen = d < -0.005
        if not pen.any():
            continue
        checked += 1
        Jfd = np.column_stack([
            (world.distances(q + h * e) - world.distances(q - h * e)) / (2 * h) for e in np.eye(7)
        ])
        err = np.linalg.norm(J - Jfd, axis=1)[pen] / np.maximum(np.linalg.norm(J, axis=1)[pen], 1e-3)
        assert np.median(err) < 1e-3


def test_callback_and_its_jacobian_match_the_world(world, task):
    cb = CollisionCallback(world)
    q = ca.MX.sym("q", 7)
    d = cb(q)
    f = ca.Function("f", [q], [d, ca.jacobian(d, q)])
    for q0 in task.starts[:3]:
        d_ref, J_ref = world.distances_and_jacobian(q0)
        d_cb, J_cb = f(q0)
        np.testing.assert_allclose(np.array(d_cb).ravel(), d_ref, atol=1e-12)
        np.testing.assert_allclose(np.array(J_cb), J_ref, atol=1e-12)
    assert cb.jacobian_callback is not None


def test_collision_free_checks(world, task):
    margin = task.tolerances.collision_margin
    for q in task.starts:
        assert world.is_collision_free(q, margin)
        assert world.min_distance(q) == pytest.approx(world.distances(q).min())
    q = np.array([1.57, 1.7, 0.0, -0.1, 0.0, 1.0, 0.0])  # stretched sideways down into the table
    assert not world.is_collision_free(q)
    a, b, d = world.closest_pair(q)
    assert b == "table" and d < 0


def test_world_rejects_bad_configuration(world):
    from models.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="7 finite"):
        world.distances(np.zeros(6))
    with pytest.raises(InvalidInputError, match="7 finite"):
        world.distances(np.full(7, np.nan))


def test_callback_constraint_solves_an_ik(panda, world, task):
    """A small IPOPT problem using the callback (limited-memory Hessian) keeps every pair apart."""
    from robot.panda import HAND_FRAME, solve_cup_ik, symbolic_fk

    cb = CollisionCallback(world)
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    margin = task.tolerances.collision_margin
    p_start, _ = frame_pose(panda, task.starts[0], HAND_FRAME, task.cup.placement)
    goal = p_start + np.array([0.0, 0.05, 0.0])  # 5 cm closer to the open side
    r = solve_cup_ik(fk, goal, task.starts[0], panda.lower, panda.upper, yaw=np.pi / 2,
                     constraint=lambda q: cb(q), constraint_lower=margin)
    assert r.success, r
    assert world.is_collision_free(r.q, margin - 1e-6)


def test_pair_subsets_equal_the_full_rows(world, panda):
    """``pair_distances_and_jacobian`` places only the bodies of the asked pairs: its distances equal the full
    result's exactly, whatever subset (obstacle, link-link and cup pairs) and call order, and its Jacobian
    rows to the last bit of the batched product's rounding."""
    rng = np.random.default_rng(3)
    for q in _separated_configurations(world, panda, 4, 0.01, seed=9):
        world.distances_and_jacobian(q + 0.05)  # leave every body placed elsewhere
        world._cache_q = None
        d, J = world.distances_and_jacobian(q)
        for _ in range(5):
            pairs = rng.choice(world.n_pairs, size=rng.integers(1, 6), replace=False)
            world.pair_distances_and_jacobian(q + 0.1, pairs[::-1])  # other bodies moved in between
            ds, Js = world.pair_distances_and_jacobian(q, pairs)
            np.testing.assert_array_equal(ds, d[pairs])
            np.testing.assert_allclose(Js, J[pairs], rtol=1e-12, atol=1e-15)


def test_batched_pairs_equal_one_configuration_at_a_time(world, panda):
    """``batch_pair_distances_and_jacobian``: many configurations, each with its own pairs (some none), equal
    ``pair_distances_and_jacobian`` called for each, bitwise (the rollouts' barrier relies on it; each
    configuration's Jacobian must be its own, not the last one computed)."""
    rng = np.random.default_rng(4)
    Q = np.array(_separated_configurations(world, panda, 5, 0.01, seed=11))
    pairs = [rng.choice(world.n_pairs, size=k, replace=False) for k in (3, 0, 1, 5, 2)]
    row, d, J = world.batch_pair_distances_and_jacobian(Q, pairs)
    np.testing.assert_array_equal(row, np.repeat(np.arange(5), [3, 0, 1, 5, 2]))
    for i, (q, p) in enumerate(zip(Q, pairs)):
        ds, Js = world.pair_distances_and_jacobian(q, p)
        np.testing.assert_array_equal(d[row == i], ds)
        np.testing.assert_array_equal(J[row == i], Js)

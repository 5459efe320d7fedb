"""The clearance barrier: its broad phase, its constraint rows, its QP, and the clearance it keeps."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from models.errors import InvalidInputError
from robot.panda.clearance_barrier import ClearanceBarrier
from robot.panda.collision import CollisionWorld
from robot.panda.task_space import CupFeatures, TaskSpacePolicy


@pytest.fixture(scope="module")
def world(panda, task):
    return CollisionWorld(panda, task)


@pytest.fixture(scope="module")
def barrier(world, task):
    return ClearanceBarrier.for_task(task, world)


def _near_configurations(world, panda, n, seed, low=0.0, high=0.06):
    """Random configurations whose smallest clearance lies in ``[low, high)`` (some pair near an obstacle)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(panda.lower, panda.upper)
        if low <= world.min_distance(q) < high:
            out.append(q)
    return np.array(out)


def test_for_task_settings_and_validation(world, task):
    b = ClearanceBarrier.for_task(task, world)
    m = task.tolerances.collision_margin
    assert b.safety == m / 2 and b.influence == pytest.approx(m / 2 + 0.04) and b.dt == task.dt
    with pytest.raises(InvalidInputError, match="influence must be finite and > safety"):
        ClearanceBarrier(world, safety=0.02, influence=0.01, rate=0.1, dt=0.05)
    with pytest.raises(InvalidInputError, match="one step could cross the safety distance"):
        ClearanceBarrier(world, safety=0.0, influence=0.04, rate=1.0, dt=0.05)
    with pytest.raises(InvalidInputError, match="needs a CollisionWorld"):
        ClearanceBarrier(object(), safety=0.0, influence=0.04, rate=0.1, dt=0.05)


def test_inflated_broad_phase_keeps_every_pair_within_the_inflation(world, panda, barrier):
    """``candidates(inflate=δ)`` may only drop pairs farther than δ (checked against all FCL distances)."""
    Q = _near_configurations(world, panda, 20, seed=1, high=0.04)
    delta = barrier.influence
    near = barrier.check.candidates(*barrier.check.poses(Q), inflate=delta)
    D = np.array([world.distances(q) for q in Q])
    assert np.all(near[D <= delta])
    assert near.sum() < 0.5 * near.size  # it does prune


def test_pair_rows_equal_the_full_jacobian_and_central_differences(world, panda, barrier):
    """G = the full Jacobian's rows (checked against differences on all pairs in test_panda_collision.py),
    and against central differences on these near pairs: within 4.5 cm the hulls' nearest features switch
    inside ±h on some rows (measured on these 12 configurations: 21 rows, median 1e-5, 86 % within 5 %)."""
    h = 3e-4
    rel = []
    for q in _near_configurations(world, panda, 12, seed=2, low=0.005, high=0.04):
        pairs, G, hk = barrier.constraints(q)
        assert len(pairs) > 0
        d_full, J_full = world.distances_and_jacobian(q)
        np.testing.assert_allclose(G, J_full[pairs], atol=1e-12)
        d = d_full[pairs]
        assert np.all(d < barrier.influence)
        np.testing.assert_allclose(hk, -barrier.rate * (d - barrier.safety) / (barrier.influence - barrier.safety))
        fd = np.column_stack([(world.distances(q + h * e)[pairs] - world.distances(q - h * e)[pairs]) / (2 * h)
                              for e in np.eye(7)])
        rel.append(np.linalg.norm(G - fd, axis=1) / np.maximum(np.linalg.norm(G, axis=1), 1e-3))
    rel = np.concatenate(rel)
    assert rel.size >= 12 and np.median(rel) < 1e-3 and np.mean(rel < 0.05) > 0.6


def test_solve_matches_a_generic_qp_solver(barrier):
    """The dual NNLS against SLSQP on the primal, on random strictly convex problems with violated rows."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        m = int(rng.integers(1, 5))
        A = rng.normal(size=(7, 7))
        H = A @ A.T + 0.1 * np.eye(7)
        G = rng.normal(size=(m, 7))
        u = rng.normal(size=7)
        h = G @ u + rng.uniform(0.1, 1.0, m) * rng.choice([-1, 1], m)  # some rows violated, some not
        x = barrier.solve(u, H, G, h)
        ref = minimize(lambda z: 0.5 * (z - u) @ H @ (z - u), u, jac=lambda z: H @ (z - u), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda z: G @ z - h, "jac": lambda z: G}],
                       options={"ftol": 1e-12, "maxiter": 500})
        assert ref.success
        np.testing.assert_allclose(x, ref.x, atol=1e-5)
        assert np.all(G @ x >= h - 1e-6)


def test_filter_is_the_identity_where_no_row_is_violated(world, panda, barrier):
    rng = np.random.default_rng(4)
    Q = _near_configurations(world, panda, 5, seed=4, low=0.06, high=1.0)  # nothing within the influence
    U = rng.normal(size=Q.shape)
    assert np.array_equal(barrier.filter(Q, U), U)
    q = _near_configurations(world, panda, 1, seed=5, low=0.01, high=0.03)[0]
    pairs, G, h = barrier.constraints(q)
    away = G.sum(axis=0)  # increases every active clearance to first order when all rows agree
    if np.all(G @ away > 0):
        assert np.array_equal(barrier.filter(q[None], away[None]), away[None])


def test_motion_toward_a_wall_keeps_the_safety_distance(world, panda, task, barrier):
    """A constant command that drives the arm into an obstacle: unfiltered it penetrates, filtered the
    smallest clearance stays above d_s (up to the explicit step's second-order error, measured < 1 mm)."""
    q0 = np.asarray(task.target.configuration, dtype=float)
    d, J = world.distances_and_jacobian(q0)
    k = int(np.argmin(d))
    u = -0.5 * J[k] / np.linalg.norm(J[k])  # straight down the gradient of the closest pair
    dt, steps = task.dt, 60
    q, free = q0.copy(), []
    for _ in range(steps):
        q = q + dt * u
        free.append(world.min_distance(q))
    assert min(free) < 0  # not vacuous: without the filter it collides
    q, kept = q0.copy(), []
    for _ in range(steps):
        q = q + dt * barrier.filter(q[None], u[None])[0]
        kept.append(world.min_distance(q))
    assert min(kept) > barrier.safety - 1e-3


def test_task_space_policy_filters_through_the_barrier(panda, task, world, barrier):
    """The IK layer's command with a barrier is the barrier's filter of the command without it, with J's metric."""
    features = CupFeatures(panda, task.cup.placement)

    class Down:
        def predict(self, Phi):
            return np.tile([0.0, 0.0, -0.3, 0.0], (len(Phi), 1))

    plain = TaskSpacePolicy(Down(), features, task.target.configuration)
    safe = TaskSpacePolicy(Down(), features, task.target.configuration, barrier=barrier)
    Q = np.asarray(task.target.configuration, dtype=float)[None]
    _, _, J = features.evaluate_batch(Q)
    U = plain.predict(Q)
    np.testing.assert_allclose(safe.predict(Q), barrier.filter(Q, U, J), atol=1e-12)
    assert not np.allclose(safe.predict(Q), U)  # the cup 2.5 cm above the floor, moving down: filtered

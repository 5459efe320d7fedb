"""The goal ball (docs/math.md §8): the projection by brute force, convergence of adversarial fields, the fit's rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.errors import InvalidInputError
from models.goal_ball import RADIUS_FRACTION, RATE_QUANTILE, GoalBall


def test_projection_is_the_nearest_action_meeting_the_rate_in_the_ball_and_the_identity_elsewhere():
    rng = np.random.default_rng(0)
    ball = GoalBall([0.5, -0.2], radius=0.4, rate=1.5)
    X = ball.goal + rng.uniform(-0.6, 0.6, size=(400, 2))
    U = rng.normal(size=(400, 2))
    P = ball.project(X, U)
    e = X - ball.goal
    d2 = np.sum(e * e, axis=1)
    inside = d2 <= ball.radius ** 2
    assert np.all(np.sum(e * P, axis=1)[inside] <= -ball.rate * d2[inside] + 1e-12)
    assert np.array_equal(P[~inside], U[~inside])
    met = inside & (np.sum(e * U, axis=1) <= -ball.rate * d2)
    assert np.array_equal(P[met], U[met])
    # brute force: the nearest point of a dense grid of actions meeting the constraint
    angles = np.linspace(0, 2 * np.pi, 721)[:-1]
    for i in np.flatnonzero(inside & ~met)[:20]:
        radii = np.linspace(0, 6, 1201)
        grid = U[i] + (radii[:, None, None] * np.stack([np.cos(angles), np.sin(angles)], 1)[None]).reshape(-1, 2)
        ok = grid @ e[i] <= -ball.rate * d2[i]
        nearest = np.min(np.linalg.norm(grid[ok] - U[i], axis=1))
        assert np.linalg.norm(P[i] - U[i]) <= nearest + 1e-9
        assert np.linalg.norm(P[i] - U[i]) >= nearest - 6 / 1200 - 1e-9


@pytest.mark.parametrize("field", ["away", "spurious"])
def test_an_adversarial_field_converges_inside_the_ball_within_the_rate_bound(field):
    """A field pushing away from the goal, or with an attractor off the goal inside the ball: projected,
    every start in the ball reaches the tolerance within ln(r / tol) / κ (plus one step)."""
    goal = np.array([1.0, 2.0])
    ball = GoalBall(goal, radius=0.5, rate=2.0)
    attractor = goal + np.array([0.3, 0.0])

    def velocity(x):
        return 3.0 * (x - goal) if field == "away" else -4.0 * (x - attractor)

    dt, tol = 1e-3, 1e-3
    bound = math.log(ball.radius / tol) / ball.rate
    for angle in np.linspace(0, 2 * np.pi, 9)[:-1]:
        x = goal + 0.49 * np.array([np.cos(angle), np.sin(angle)])
        t = 0.0
        while np.linalg.norm(x - goal) > tol:
            x = x + dt * ball.project(x[None], velocity(x)[None])[0]
            t += dt
            assert np.linalg.norm(x - goal) <= ball.radius  # never leaves the ball
            assert t <= bound + dt
    assert np.allclose(ball.project(goal[None], np.array([[1.0, 1.0]])), [[1.0, 1.0]])  # e = 0: unchanged


def _demos():
    """Two demonstrations: a loop away from the goal far out, then an exponential approach at rates 2 and 3."""
    t = np.linspace(0, 3, 301)
    out = []
    for rate, phase in ((2.0, 0.0), (3.0, 1.0)):
        r = 2.0 * np.exp(-rate * t)
        x = np.stack([r * np.cos(phase), r * np.sin(phase)], 1)
        u = -rate * x
        loop = np.array([[3.0, 0.0], [3.5, 0.0]])  # moving away from the goal at distance 3
        out.append((np.vstack([loop, x]), np.vstack([[[1.0, 0.0]] * 2, u])))
    return np.vstack([s for s, _ in out]), np.vstack([a for _, a in out])


def test_fit_takes_the_radius_from_the_nearest_sample_moving_away_and_a_low_quantile_of_the_rates():
    S, A = _demos()
    ball = GoalBall.fit([0.0, 0.0], S, A, tolerance=0.01)
    assert ball.radius == pytest.approx(RADIUS_FRACTION * 3.0)
    d = np.linalg.norm(S, axis=1)
    inside = (d > 0.01) & (d <= ball.radius)
    rates = -np.sum(S * A, axis=1)[inside] / d[inside] ** 2
    assert ball.rate == pytest.approx(np.quantile(rates, RATE_QUANTILE))
    assert 2.0 - 1e-9 <= ball.rate <= 3.0 + 1e-9
    # the demonstrations themselves meet the constraint but for the quantile's share
    P = ball.project(S, A)
    assert np.mean(np.any(P != A, axis=1)[inside]) <= RATE_QUANTILE + 1e-9


def test_fit_scales_with_the_length_unit():
    S, A = _demos()
    a = GoalBall.fit([0.0, 0.0], S, A, tolerance=0.01)
    b = GoalBall.fit([0.0, 0.0], 1000 * S, 1000 * A, tolerance=10.0)
    assert b.radius == pytest.approx(1000 * a.radius, rel=1e-12) and b.rate == pytest.approx(a.rate, rel=1e-12)
    X = np.random.default_rng(1).uniform(-1.5, 1.5, (50, 2))
    U = np.random.default_rng(2).normal(size=(50, 2))
    assert np.allclose(b.project(1000 * X, 1000 * U), 1000 * a.project(X, U), rtol=1e-12, atol=1e-9)


def test_fit_without_samples_in_the_ball_gives_none_and_bad_input_is_named():
    S = np.array([[1.0, 0.0], [0.5, 0.0]])
    assert GoalBall.fit([0.0, 0.0], S, np.array([[1.0, 0.0], [-1.0, 0.0]]), tolerance=0.6) is None
    assert GoalBall.fit([0.0, 0.0], S, -S, tolerance=2.0) is None  # every sample within the tolerance
    with pytest.raises(InvalidInputError, match="states and actions"):
        GoalBall.fit([0.0, 0.0], S, np.zeros((3, 2)), tolerance=0.1)
    with pytest.raises(InvalidInputError, match="tolerance"):
        GoalBall.fit([0.0, 0.0], S, -S, tolerance=float("nan"))
    with pytest.raises(InvalidInputError, match="radius"):
        GoalBall([0.0, 0.0], radius=0.0, rate=1.0)
    with pytest.raises(InvalidInputError, match="rate"):
        GoalBall([0.0, 0.0], radius=1.0, rate=-1.0)
    with pytest.raises(InvalidInputError):
        GoalBall.fit([0.0, 0.0], np.array([[np.nan, 0.0]]), np.zeros((1, 2)), tolerance=0.1)

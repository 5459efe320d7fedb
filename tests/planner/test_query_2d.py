"""Queries on the 2D task: feasible by an independent check, globally and locally optimal, reproducible."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scipy.stats import multivariate_normal

from models import BGMMPolicy, renyi2
from planner.figures import grid
from planner.query import QueryPlanner, QueryResult
from robot.point2d.world import Point2DWorld
from robot.registry import DEFAULTS, build_problem
from robot.tasks import load_task

LAYOUTS = ["reach2d", "reach2d_corridor"]
D = DEFAULTS["point2d"]
#: The optimality checks evaluate the target on a 400 x 400 grid; they need a policy, not
#: the kind's default size (20 components, ~5x the pairs and memory of 8).
N_COMPONENTS = 8


def _log_target_by_hand(pts, task, policy, beta):
    """``log p̃`` in numpy (math.md §6): H2 of the epistemic conditional + β log N(x | uniform moments).

    Shares no code with the CasADi target the planner optimises; 0.5 s for 160k points
    (the CasADi point function mapped over them took ~80 s).
    """
    low, high = np.asarray(task.low, float), np.asarray(task.high, float)
    h2 = np.concatenate([renyi2(policy.condition(c).moment_matched("epistemic"))
                         for c in np.array_split(pts, max(1, len(pts) // 4000))])
    prior = multivariate_normal((low + high) / 2, np.diag((high - low) ** 2 / 12)).logpdf(pts)
    return h2 + beta * prior


def _clearances_by_hand(pts, task):
    """:func:`_clearance_by_hand` for many points at once (same formula, vectorised)."""
    best = np.full(len(pts), np.inf)
    for o in task.obstacles:
        lo = np.asarray(o.center) - np.asarray(o.half_size)
        hi = np.asarray(o.center) + np.asarray(o.half_size)
        inside = np.all((pts > lo) & (pts < hi), axis=1)
        depth = -np.min(np.minimum(pts - lo, hi - pts), axis=1)
        best = np.minimum(best, np.where(inside, depth, np.linalg.norm(pts - np.clip(pts, lo, hi), axis=1)))
    return best


def _clearance_by_hand(x, task):
    """Exact distance from a point to the nearest rectangle, written independently of the task code."""
    best = np.inf
    for o in task.obstacles:
        lo = np.asarray(o.center) - np.asarray(o.half_size)
        hi = np.asarray(o.center) + np.asarray(o.half_size)
        nearest = np.clip(x, lo, hi)
        inside = np.all((x > lo) & (x < hi))
        d = -np.min(np.minimum(x - lo, hi - x)) if inside else np.linalg.norm(x - nearest)
        best = min(best, d)
    return best


@pytest.fixture(scope="module", params=LAYOUTS)
def planned(request):
    task = load_task(request.param)
    world = Point2DWorld(task)
    demos = [world.demonstrate(s) for s in world.initial_starts()]
    policy = BGMMPolicy(N_COMPONENTS, random_state=0).fit(
        np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
    )
    problem = build_problem(task, policy)
    planner = QueryPlanner(problem.terms, problem.constraints, problem.low, problem.high,
                           n_components=D["q_components"], n_draws=D["n_draws"],
                           extra_starts=D["extra_starts"], feasibility=problem.feasibility)
    result = planner.plan(n_queries=3)
    return task, policy, planner, result


def test_every_query_is_feasible_by_an_independent_check(planned):
    task, _, _, result = planned
    assert result.queries
    for q in result.queries + result.candidates:
        x = np.array(q.x)
        assert np.all(x >= task.low) and np.all(x <= task.high)
        assert _clearance_by_hand(x, task) >= task.query_margin - 1e-9
        assert q.margin >= 0


def test_best_query_is_the_global_maximum_of_a_dense_grid(planned):
    task, policy, planner, result = planned
    beta = planner.target.terms[1].beta
    (con,) = planner.solver.constraints
    _, _, pts = grid(task.low, task.high, 401)
    # the NLP keeps margin + bias of the smooth distance (see the local-maximum test below)
    free = _clearances_by_hand(pts, task) >= task.query_margin + con.bias(con.tau, 2)
    grid_max = _log_target_by_hand(pts[free], task, policy, beta).max()
    best = result.best
    assert best.status == "Solve_Succeeded"
    x = np.array(best.x)
    assert best.log_target == pytest.approx(_log_target_by_hand(x[None], task, policy, beta)[0], abs=1e-9)
    # No feasible node scores higher than the best query, and the nodes come as close as the
    # grid step h = 0.005 allows. Measured best - grid max: +3.0e-5 on reach2d (an interior
    # optimum, |∇| = 4e-8: the curvature over h) and +2.9e-3 on the corridor (on the clearance
    # constraint, |∇| = 0.65: 0.91 h |∇|). Bounds: >= 0 (slack 1e-9), and <= √2 h |∇| + 3e-4
    # (factors 1.55 and 10 on the measured parts).
    gap = best.log_target - grid_max
    h = 0.005
    assert gap >= -1e-9
    assert gap <= np.sqrt(2) * h * np.linalg.norm(planner.target.gradient(x[None])) + 3e-4
    assert best.log_target == max(c.log_target for c in result.candidates)


def test_each_query_is_a_local_maximum_among_feasible_neighbours(planned):
    """No point of a small ball keeping the planner's clearance scores higher.

    The NLP keeps ``margin + bias`` with the smooth distance (``BoxClearance.bias``
    bounds its over-estimate), so that is the clearance the neighbours keep here.
    """
    task, _, planner, result = planned
    (con,) = planner.solver.constraints
    clearance = task.query_margin + con.bias(con.tau, 2)
    rng = np.random.default_rng(0)
    for q in result.candidates:
        x = np.array(q.x)
        ball = x + 0.02 * rng.uniform(-1, 1, (3000, 2))
        ok = _clearances_by_hand(ball, task) >= clearance
        ok &= np.all((ball >= task.low) & (ball <= task.high), axis=1)
        vals = planner.target.evaluate(ball[ok])
        assert vals.max() <= q.log_target + 1e-7


def test_log_target_of_a_query_is_the_target_at_that_point(planned):
    _, _, planner, result = planned
    for q in result.candidates:
        assert planner.target.evaluate(np.array(q.x)[None])[0] == pytest.approx(q.log_target, abs=1e-9)
        assert sum(q.terms.values()) == pytest.approx(q.log_target, abs=1e-9)


def test_first_query_comes_from_the_highest_weight_component_that_converged(planned):
    _, _, _, result = planned
    weights = [c.component_weight for c in result.candidates]
    assert result.queries[0].component_weight == max(weights)
    xs = [tuple(np.round(q.x, 6)) for q in result.queries]
    assert len(set(xs)) == len(xs)  # distinct


def test_q_fit_decreases_its_objective(planned):
    _, _, planner, result = planned
    fit = planner.qfit.fit(planner.target.parameters(), init=planner.initial_q())
    assert fit.kl_history[-1] < fit.kl_history[0]
    assert all(b <= a + 1e-12 for a, b in zip(fit.kl_history, fit.kl_history[1:]))
    assert fit.kl == pytest.approx(result.q_kl)


def test_q_fit_puts_a_weighted_component_near_the_grid_maximum(planned):
    task, policy, planner, result = planned
    _, _, pts = grid(task.low, task.high, 201)
    free = _clearances_by_hand(pts, task) >= task.query_margin
    vals = _log_target_by_hand(pts, task, policy, planner.target.terms[1].beta)
    x_max = pts[free][np.argmax(vals[free])]
    # within two standard deviations (Mahalanobis) of a component holding >= 10 % of the mass
    diff = x_max - result.q.means
    maha = np.sqrt(np.einsum("ki,kij,kj->k", diff, np.linalg.inv(result.q.covariances), diff))
    assert np.any((maha < 2.0) & (result.q.weights >= 0.1))


def test_result_is_immutable_and_serialises(planned):
    _, _, _, result = planned
    assert isinstance(result, QueryResult)
    with pytest.raises(AttributeError):
        result.q_entropy = 0.0
    d = json.loads(result.to_json())
    assert d["queries"][0]["x"] == list(result.queries[0].x)
    assert set(d["timings"]) >= {"q_fit", "multistart", "total"}


def test_same_seed_gives_the_same_queries(planned):
    task, policy, planner, result = planned
    problem = build_problem(task, policy)
    again = QueryPlanner(problem.terms, problem.constraints, problem.low, problem.high,
                         n_components=D["q_components"], n_draws=D["n_draws"],
                           extra_starts=D["extra_starts"], feasibility=problem.feasibility)
    res2 = again.plan(n_queries=3)
    assert [q.x for q in res2.queries] == [q.x for q in result.queries]
    assert res2.q_entropy == result.q_entropy

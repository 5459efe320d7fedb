"""The ``planned`` strategy: its queries are converged feasible optima of its planner; its terms' math by brute force."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InvalidInputError
from planner.loop import ActiveLearner
from planner.multistart import SUCCESS_STATUSES
from planner.strategies import PlannedStrategy, make_strategy
from planner.terms import FailureShare, FailureVisitDensity, InformationDensity, Novelty, arc_length_resample, grid_thin
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task


def _learner(layout="reach2d_maze", seed=0, k=2, **options):
    world = Point2DWorld(load_task(layout), seed=seed)
    return ActiveLearner(world, strategy="planned", seed=seed, batch=k, monitor_starts=50,
                         strategy_options={"n_candidates": 120, **options}, evaluate=lambda policy: 0.0,
                         planner_options={"n_jobs": 1})


@pytest.fixture(scope="module")
def maze_round():
    learner = _learner()
    res, sres = learner.propose(3)
    return learner, res, sres


def test_every_query_is_a_converged_feasible_multistart_solution(maze_round):
    learner, res, sres = maze_round
    assert res is learner.results[-1]
    by_x = {c.x: c for c in res.candidates}
    feasibility = learner.problem.feasibility
    solver = learner.planner.solver
    for x in sres.queries:
        c = by_x[tuple(float(v) for v in x)]  # the very optimum IPOPT returned
        assert c.status in SUCCESS_STATUSES
        assert feasibility(x) >= 0 and c.margin >= 0  # the task's exact check
        assert solver.constraint_margin(x) >= -1e-6  # the NLP's rows and box
        assert _independent_clearance(learner.world.task, x) >= learner.world.task.query_margin - 1e-9
    assert np.all(np.diff(sres.scores) <= 1e-12) or len(sres.queries) <= 3


def _independent_clearance(task, x) -> float:
    """The exact box distance from ``x`` to the nearest rectangle (inf without one)."""
    out = np.inf
    for o in task.obstacles:
        q = np.abs(np.asarray(x) - np.asarray(o.center)) - np.asarray(o.half_size)
        out = min(out, float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0)))
    return out


def test_the_batch_is_k_distinct_optima_and_starts_include_the_rollout_candidates(maze_round):
    learner, res, sres = maze_round
    first = sres.queries[:3]
    assert len(first) == 3
    assert min(np.linalg.norm(a - b) for i, a in enumerate(first) for b in first[i + 1:]) > 1e-3
    assert res.n_starts == learner.planner.n_components + learner.planner.extra_starts + learner.strategy.seeds
    assert sres.info["fallback"] is None and sres.info["n_optima"] == len(res.candidates)
    assert sres.info["seeded_by"] in ("candidate", "q", "uniform")


def test_the_planner_is_built_on_the_rollout_terms_with_the_tasks_constraints(maze_round):
    learner, _, _ = maze_round
    names = learner.planner.target.names
    assert {"failure_visits", "novelty", "failure_share", "region_prior"} <= set(names)
    assert not any(isinstance(t, InformationDensity) for t in learner.planner.target.terms)
    assert [type(c) for c in learner.planner.solver.constraints] == [type(c) for c in learner.problem.constraints]


def test_planned_is_deterministic_with_a_seed():
    a = _learner("reach2d", seed=3, k=1).propose(2)[1]
    b = _learner("reach2d", seed=3, k=1).propose(2)[1]
    np.testing.assert_array_equal(a.queries, b.queries)


def test_a_strategy_that_does_not_plan_builds_no_planner():
    world = Point2DWorld(load_task("reach2d"), seed=0)
    learner = ActiveLearner(world, strategy="visits", seed=0, monitor_starts=50, strategy_options={"n_candidates": 60},
                            evaluate=lambda policy: 0.0, planner_options={"n_jobs": 1})
    learner.propose(1)
    assert learner._planner is None and not learner.results


def test_options_are_checked_and_the_context_must_carry_the_planner():
    with pytest.raises(InvalidInputError, match="'reach' must be finite and > 0"):
        PlannedStrategy(reach=0.0)
    with pytest.raises(InvalidInputError, match="'seeds' must be >= 0"):
        make_strategy("planned", seeds=-1)
    with pytest.raises(InvalidInputError, match="'max_centres' must be an integer"):
        make_strategy("planned", max_centres=1.5)
    learner = _learner("reach2d", k=1)
    with pytest.raises(InvalidInputError, match="needs its query planner"):
        learner.strategy.query(learner.context(None), k=1)


def test_the_density_counts_each_failing_path_passing_near_once_by_brute_force():
    """exp(ρ) - ε is the direct kernel sum over the resampled centres; a straight path through x adds about 1,
    whatever its speed, and a path that stalls adds no more than one that does not."""
    scale = np.array([2.0, 2.0])
    r = 0.05
    term = FailureVisitDensity(2, reach=r, max_centres=500)
    slow = np.column_stack([np.linspace(-0.8, 0.8, 400), np.zeros(400)])
    fast = slow[::20]
    stalled = np.concatenate([slow[:200], np.repeat(slow[200:201], 300, axis=0), slow[200:]])
    x = np.array([[0.013], [0.0]])
    counts = []
    for paths in ([slow], [fast], [stalled], [slow, slow + [0.0, 0.01]]):
        term.set_paths(paths, scale)
        value = term.value_and_gradient(x, term.parameters())[0][0]
        centres = np.concatenate([arc_length_resample(p / scale, r) for p in paths])
        brute = sum(np.exp(-np.sum((x[:, 0] / scale - c) ** 2) / (2 * r * r)) for c in centres) / np.sqrt(2 * np.pi)
        assert np.exp(value) - term.floor == pytest.approx(brute, rel=1e-10)
        counts.append(brute)
    assert counts[0] == pytest.approx(1.0, abs=0.05)
    assert counts[1] == pytest.approx(counts[0], abs=0.05) and counts[2] == pytest.approx(counts[0], abs=0.05)
    assert counts[3] == pytest.approx(2.0, abs=0.1)


def test_more_centres_than_the_maximum_keep_the_total_weight():
    scale = np.ones(2)
    paths = [np.column_stack([np.linspace(0, 1, 50), np.full(50, 0.1 * j)]) for j in range(10)]
    full = FailureVisitDensity(2, reach=0.05, max_centres=1000).set_paths(paths, scale)
    capped = FailureVisitDensity(2, reach=0.05, max_centres=50).set_paths(paths, scale)
    assert capped.n_used == 50 and full.n_used > 50
    weight = lambda t: np.sum(np.exp(t.parameters()[-t.size:]))  # noqa: E731
    assert weight(capped) == pytest.approx(weight(full), rel=1e-12)


def test_the_novelty_is_the_log_distance_to_the_nearest_state_within_its_bounds_by_brute_force():
    rng = np.random.default_rng(2)
    scale = np.array([2.0, 1.0])
    states = rng.uniform(-1, 1, (300, 2)) * [1.0, 0.5]
    term = Novelty(2, width=0.025, max_states=2000).set_states(states, scale)
    kept = grid_thin(states / scale, 0.025, 2000)
    assert len(kept) == term.n_used
    X = rng.uniform(-1.5, 1.5, (2, 40))
    nu = term.value_and_gradient(X, term.parameters())[0]
    S = np.exp(2 * nu) - term.tau
    d2 = np.array([np.min(np.sum((x / scale - kept) ** 2, axis=1)) for x in X.T])
    assert np.all(S >= d2 - 1e-12) and np.all(S <= d2 + term.tau * np.log(len(kept)) + 1e-12)
    # the thinning moves the nearest state by at most one cell's diagonal
    exact = np.array([np.min(np.linalg.norm(x / scale - states / scale, axis=1)) for x in X.T])
    assert np.all(np.abs(np.sqrt(d2) - exact) <= 0.025 * np.sqrt(2) + 1e-12)


def test_arc_length_resample_spacing_and_a_path_that_never_moves():
    path = np.column_stack([np.linspace(0, 1, 1000) ** 2, np.zeros(1000)])
    pts = arc_length_resample(path, 0.1)
    np.testing.assert_allclose(np.diff(pts[:, 0]), 0.1, atol=1e-9)
    assert len(arc_length_resample(np.zeros((30, 2)), 0.1)) == 1


def test_the_failure_share_is_the_smoothed_share_of_failing_candidates_by_brute_force():
    rng = np.random.default_rng(5)
    scale, h, eps = np.array([2.0, 2.0]), 0.05, 0.01
    C = rng.uniform(-1, 1, (200, 2))
    fail = C[:, 0] + C[:, 1] > 0
    term = FailureShare(2, width=h, max_candidates=250, floor=eps).set_candidates(C, fail, scale)
    X = rng.uniform(-1, 1, (2, 30))
    phi = term.value_and_gradient(X, term.parameters())[0]
    for x, v in zip(X.T, phi):
        k = np.exp(-np.sum(((x - C) / scale) ** 2, axis=1) / (2 * h * h))
        assert v == pytest.approx(np.log((eps + k[fail].sum()) / (eps + k.sum())), abs=1e-10)
    deep_fail, deep_success = np.array([[0.6], [0.6]]), np.array([[-0.6], [-0.6]])
    p = term.parameters()
    assert term.value_and_gradient(deep_fail, p)[0][0] > -0.05 > term.value_and_gradient(deep_success, p)[0][0]


def test_every_first_query_is_predicted_to_fail_with_the_failure_share(maze_round):
    _, _, sres = maze_round
    assert sres.info["predicted_success_at_queries"] == 0.0


def test_rank_visits_puts_the_optimum_with_the_best_visits_score_first():
    """``rank="visits"``: every query is still an optimum of the planner, and the first one scores as a
    visits start (so it is predicted to fail)."""
    learner = _learner(k=1, rank="visits")
    res, sres = learner.propose(1)
    optima = {c.x for c in res.candidates}
    assert all(tuple(q) in optima for q in sres.queries)
    Q = np.array([c.x for c in res.candidates])
    out = learner.model.simulate(learner.poe, Q, record=True)
    assert not np.all(out.success), "the maze's first round has predicted failures among the optima"
    assert sres.info["visits_score"] > 0
    first = learner.model.simulate(learner.poe, sres.queries[:1]).success
    assert not first[0]  # a positive visits score is a predicted failure
    with pytest.raises(InvalidInputError, match="'rank' must be 'target' or 'visits'"):
        PlannedStrategy(rank="best")

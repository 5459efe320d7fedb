"""Query strategies: feasible queries on every layout, the pairing of the benchmark, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.errors import ActiveBGMMError, InvalidInputError
from planner.loop import ActiveLearner
from planner.strategies import STRATEGIES, CoverageStrategy, QueryContext, make_strategy
from planner.strategies.coverage import farthest_first, greedy_coverage
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task
from robot.point2d.task import Point2DTask

LAYOUTS = ["reach2d", "reach2d_corridor", "reach2d_maze"]


def _feasible(task, x) -> bool:
    """Independent check: inside the region, and the exact box distance to every rectangle >= the query margin."""
    x = np.asarray(x, dtype=float)
    if np.any(x < task.low) or np.any(x > task.high):
        return False
    for o in task.obstacles:
        q = np.abs(x - np.asarray(o.center)) - np.asarray(o.half_size)
        d = np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0)
        if d < task.query_margin - 1e-9:
            return False
    return True


def _queries(task, name, k=2, seed=0):
    learner = ActiveLearner(Point2DWorld(task, seed=seed), strategy=name, seed=seed, batch=k,
                            monitor_q=name == "paper", monitor_starts=50,
                            strategy_options={"n_candidates": 60} if name in ("coverage", "rollout_uncertainty", "frontier", "staged", "visits", "planned") else None,
                            evaluate=lambda policy: 0.0, planner_options={"n_jobs": 1})
    if learner.strategy.needs_planner:
        return learner, learner.propose(k)[1]
    res = learner.plan() if learner.strategy.needs_result else None
    return learner, learner.strategy.query(learner.context(res), k=k)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_every_strategy_returns_feasible_ranked_queries(layout, name):
    task = load_task(layout)
    learner, res = _queries(task, name)
    assert len(res.queries) >= 2 and res.queries.shape[1] == 2
    assert all(_feasible(task, x) for x in res.queries), res.queries
    assert not res.queries.flags.writeable


def _random_task(seed: int) -> Point2DTask:
    """A random layout: 1-3 rectangles in [-1, 1]², the goal and two starts clear of them."""
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        n = int(rng.integers(1, 4))
        obstacles = [{"center": rng.uniform(-0.6, 0.6, 2).round(3).tolist(),
                      "half_size": rng.uniform(0.05, 0.3, 2).round(3).tolist()} for _ in range(n)]
        data = {"name": f"random{seed}", "kind": "point2d", "dt": 0.05,
                "region": {"low": [-1.0, -1.0], "high": [1.0, 1.0]},
                "goal": {"position": rng.uniform(-0.8, 0.8, 2).round(3).tolist(), "tolerance": 0.05},
                "obstacles": obstacles,
                "demonstrations": {"starts": rng.uniform(-0.9, 0.9, (2, 2)).round(3).tolist()},
                "teacher": {"margin": 0.08}}
        try:
            from robot.tasks.loader import task_from_dict

            task = task_from_dict(data, "random layout")
            world = Point2DWorld(task)
            for s in task.starts:
                world.demonstrate(s)
            return task
        except ActiveBGMMError:  # an unlucky draw (start in an obstacle or without a path): draw again
            continue
    raise AssertionError("no random layout found")


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), name=st.sampled_from(["coverage", "random", "rollout_uncertainty", "frontier", "staged", "visits"]))
def test_strategies_are_feasible_on_random_layouts(seed, name):
    task = _random_task(seed)
    _, res = _queries(task, name, k=2, seed=seed % 7)
    assert all(_feasible(task, x) for x in res.queries)


def test_coverage_picks_the_densest_failing_neighbourhood_and_covers_greedily():
    # hand-checkable: 5 failures clustered at 0, 3 at 10, 1 isolated at 20, successes elsewhere
    X = np.array([[0.0], [0.01], [0.02], [0.03], [0.04], [10.0], [10.01], [10.02], [20.0], [5.0], [15.0]])
    fail = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0], dtype=bool)
    picks, counts = greedy_coverage(X, fail, radius=0.5, k=3)
    assert X[picks[0], 0] < 1 and counts.tolist() == [5.0, 3.0, 1.0]
    assert 10 <= X[picks[1], 0] < 11 and X[picks[2], 0] == 20.0
    # nothing failing: nothing picked; farthest-first spreads away from the reference
    assert len(greedy_coverage(X, np.zeros(len(X), bool), 0.5, 3)[0]) == 0
    idx = farthest_first(np.array([[0.0], [1.0], [2.0], [3.0]]), np.array([[0.0]]), 2)
    assert idx.tolist() == [3, 1]


def test_coverage_repairs_predicted_failures_and_reports_the_monitor():
    task = load_task("reach2d")
    learner, res = _queries(task, "coverage", k=1)
    out = learner.model.simulate(learner.poe, res.queries[:1])
    assert not out.success[0]  # the first query is a start the policy is predicted to fail from
    assert 0.0 <= res.info["predicted_success"] <= 1.0 and res.scores[0] >= 1


def test_bad_input_is_named():
    with pytest.raises(InvalidInputError, match="unknown strategy 'bogus'"):
        make_strategy("bogus")
    with pytest.raises(InvalidInputError, match="no option 'radius'"):
        make_strategy("random", radius=0.1)
    with pytest.raises(InvalidInputError, match="'radius' must be a number"):
        make_strategy("coverage", radius="wide")
    with pytest.raises(InvalidInputError, match="'radius' must be finite and > 0"):
        CoverageStrategy(radius=-1.0)
    with pytest.raises(InvalidInputError, match="'n_candidates' must be an integer"):
        CoverageStrategy(n_candidates=2.5)
    task = load_task("reach2d")
    learner, _ = _queries(task, "random", k=1)
    with pytest.raises(InvalidInputError, match=r"k \(queries per round\) must be an integer >= 1"):
        learner.strategy.query(learner.context(None), k=0)
    with pytest.raises(InvalidInputError, match="needs the solved query problem"):
        make_strategy("paper").query(learner.context(None), k=1)


def test_coverage_falls_back_to_exploration_when_nothing_is_predicted_to_fail():
    from planner.strategies import QueryContext

    class AlwaysSucceeds:
        def simulate(self, policy, starts, record=False):
            class Out:
                success = np.ones(len(starts), dtype=bool)

            return Out()

    rng = np.random.default_rng(0)
    ctx = QueryContext(policy=None, rollout_policy=None, low=np.zeros(2), high=np.ones(2),
                       sample=lambda n: rng.uniform(0, 1, (n, 2)), model=AlwaysSucceeds(),
                       demonstrated=np.array([[0.0, 0.0]]))
    res = CoverageStrategy(n_candidates=100, fallbacks=1).query(ctx, k=1)
    assert res.info["fallback"] == "farthest from the demonstrations" and res.info["predicted_success"] == 1.0
    assert np.linalg.norm(res.queries[0]) > 1.2  # the far corner from the demonstrated origin
    assert np.linalg.norm(res.queries[1] - res.queries[0]) > 0.5


def test_rollout_uncertainty_batch_is_spread_and_its_first_pick_unchanged():
    task = load_task("reach2d")
    learner = ActiveLearner(Point2DWorld(task), strategy="rollout_uncertainty", seed=0, monitor_q=False)
    ctx = learner.context(None)
    rng_state = learner.rng.bit_generator.state
    one = learner.strategy.query(ctx, k=1)
    learner.rng.bit_generator.state = rng_state  # the same candidates again
    three = learner.strategy.query(ctx, k=3)
    np.testing.assert_array_equal(one.queries[0], three.queries[0])
    X = (three.queries[:3] - task.low) / (task.high - task.low)
    gaps = [np.linalg.norm(X[i] - X[j]) for i in range(3) for j in range(i)]
    assert min(gaps) >= learner.strategy.radius
    with pytest.raises(InvalidInputError, match="radius"):
        make_strategy("rollout_uncertainty", radius=-1.0)


def test_a_random_layout_whose_fit_collapsed_a_component_now_fits():
    """Found by hypothesis (seed 1679, coverage): sklearn failed with an ill-defined covariance;
    the fit now retries with more regularisation (models.BGMMPolicy)."""
    task = _random_task(1679)
    learner, res = _queries(task, "coverage", k=2, seed=1679 % 7)
    assert all(_feasible(task, x) for x in res.queries)


class _Verdicts:
    """A planning model whose verdict is a fixed function of the start (for hand-checkable rankings)."""

    def __init__(self, fails):
        self.fails = fails

    def simulate(self, policy, starts, *, record=False):
        from types import SimpleNamespace

        return SimpleNamespace(success=~np.array([self.fails(x) for x in starts], dtype=bool))


def _grid_context(fails, demonstrated=np.zeros((0, 2))):
    g = np.linspace(0.0, 1.0, 11)
    C = np.array([[a, b] for a in g for b in g])
    return QueryContext(policy=None, rollout_policy=None, low=np.zeros(2), high=np.ones(2),
                        sample=lambda n: C[:n], model=_Verdicts(fails), demonstrated=demonstrated), C


def test_frontier_asks_the_failures_nearest_the_basin_of_success_by_brute_force():
    # success where x0 < 0.45: the frontier failures are the column x0 = 0.5 (0.1 from x0 = 0.4)
    ctx, C = _grid_context(lambda x: x[0] > 0.45)
    res = make_strategy("frontier", radius=0.0, fallbacks=0).query(ctx, k=11)
    np.testing.assert_allclose(res.queries[:, 0], 0.5)
    # brute force: the score is minus the distance to the nearest predicted success, failures first
    full = make_strategy("frontier", radius=0.0, fallbacks=len(C)).query(ctx, k=1)
    ok = C[C[:, 0] < 0.45]
    for x, s in zip(full.queries, full.scores):
        if x[0] > 0.45:
            assert s == pytest.approx(-np.min(np.linalg.norm(ok - x, axis=1)), abs=1e-12)
        else:
            assert s < -1.0
    assert np.all(np.diff(full.scores) <= 0) and full.info["predicted_success"] == pytest.approx(55 / 121)
    # a spread batch: the picks are >= radius apart
    spread = make_strategy("frontier", radius=0.25, fallbacks=0).query(ctx, k=3)
    assert min(np.linalg.norm(a - b) for i, a in enumerate(spread.queries) for b in spread.queries[:i]) >= 0.25


def test_frontier_without_a_success_or_a_failure_falls_back_to_the_demonstrations():
    demo = np.array([[1.0, 1.0]])
    ctx, C = _grid_context(lambda x: True, demo)
    res = make_strategy("frontier", fallbacks=0).query(ctx, k=1)
    np.testing.assert_allclose(res.queries[0], [1.0, 1.0])  # nearest to the demonstrated state
    assert res.info["fallback"] == "nearest to the demonstrations"
    ctx, C = _grid_context(lambda x: False, demo)
    res = make_strategy("frontier", fallbacks=0).query(ctx, k=1)
    np.testing.assert_allclose(res.queries[0], [0.0, 0.0])  # farthest from it
    assert res.info["fallback"] == "farthest from the demonstrations"
    with pytest.raises(InvalidInputError, match="radius"):
        make_strategy("frontier", radius=float("nan"))


class _Lines(_Verdicts):
    """Verdicts as :class:`_Verdicts`; every path runs straight from its start to ``sink`` in 20 steps."""

    def __init__(self, fails, sink):
        super().__init__(fails)
        self.sink = np.asarray(sink, dtype=float)

    def simulate(self, policy, starts, *, record=False):
        out = super().simulate(policy, starts)
        s = np.linspace(0.0, 1.0, 21)[:, None]
        out.paths = [(1 - s) * x + s * self.sink for x in starts]
        return out


def test_visits_counts_the_failing_paths_through_each_failure_by_brute_force():
    from dataclasses import replace

    fails = lambda x: x[0] > 0.45  # noqa: E731
    ctx, C = _grid_context(fails)
    ctx = replace(ctx, model=_Lines(fails, [1.0, 0.0]), low=np.zeros(2), high=np.array([2.0, 1.0]))
    reach = 0.03
    res = make_strategy("visits", radius=0.0, fallbacks=len(C), reach=reach, novelty=False).query(ctx, k=1)
    # brute force on a dense walk of every failing path, distances in units of the extent (2, 1)
    s = np.linspace(0.0, 1.0, 21)[:, None]
    F = [x for x in C if fails(x)]
    paths = [((1 - s) * x + s * np.array([1.0, 0.0])) / [2.0, 1.0] for x in F]
    for x, score in zip(res.queries, res.scores):
        if fails(x):
            want = sum(np.min(np.linalg.norm(p - x / [2.0, 1.0], axis=1)) <= reach for p in paths)
            assert score == want >= 1
        else:
            assert score == 0
    assert np.all(np.diff(res.scores) <= 0) and res.info["predicted_success"] == pytest.approx(55 / 121)
    # the failures nearest the sink are passed by the most paths; every path passes the sink itself
    assert res.scores[0] > 1 and tuple(res.queries[0]) == (1.0, 0.0)


def test_reach_in_covers_the_2d_fraction_of_the_unit_cube_by_monte_carlo():
    from planner.strategies._reach import reach_in

    assert reach_in(0.05, 2) == 0.05 and reach_in(0.0, 4) == 0.0
    rng = np.random.default_rng(0)
    want = np.pi * 0.05 ** 2  # the disc's share of the unit square
    n = 400_000
    for d in (1, 3, 4, 7):
        r = reach_in(0.05, d)
        assert r < 0.5  # the ball lies inside the cube around its centre
        inside = np.mean(np.linalg.norm(rng.random((n, d)) - 0.5, axis=1) <= r)
        assert abs(inside - want) < 5 * np.sqrt(want * (1 - want) / n), d
    with pytest.raises(ValueError, match="dimension"):
        reach_in(0.05, 0)


def test_visits_counts_paths_within_the_dimension_s_reach_in_a_4d_state_by_brute_force():
    from types import SimpleNamespace

    from planner.strategies._reach import reach_in

    rng = np.random.default_rng(1)
    C = rng.random((60, 4))
    sink = np.array([1.0, 0.5, 0.5, 0.5])
    fails = lambda x: x[0] > 0.3  # noqa: E731
    s = np.linspace(0.0, 1.0, 41)[:, None]

    class Lines4:
        def simulate(self, policy, starts, *, record=False):
            return SimpleNamespace(success=~np.array([fails(x) for x in starts]),
                                   paths=[(1 - s) * x + s * sink for x in starts])

    ctx = QueryContext(policy=None, rollout_policy=None, low=np.zeros(4), high=np.ones(4),
                       sample=lambda n: C[:n], model=Lines4(), demonstrated=np.zeros((0, 4)))
    res = make_strategy("visits", radius=0.0, fallbacks=len(C), novelty=False).query(ctx, k=1)
    r = reach_in(0.05, 4)
    F = [x for x in C if fails(x)]
    paths = [(1 - s) * x + s * sink for x in F]
    for x, score in zip(res.queries, res.scores):
        want = sum(np.min(np.linalg.norm(p - x, axis=1)) <= r for p in paths) if fails(x) else 0
        assert score == want
    assert res.scores.max() > 2  # at the 2-D reach (0.05) nearly every count would be the path's own 1


def test_visits_without_a_failure_falls_back_and_checks_its_option():
    from dataclasses import replace

    demo = np.array([[1.0, 1.0]])
    ctx, C = _grid_context(lambda x: False, demo)
    ctx = replace(ctx, model=_Lines(lambda x: False, [0.5, 0.5]))
    res = make_strategy("visits", fallbacks=0).query(ctx, k=1)
    np.testing.assert_allclose(res.queries[0], [0.0, 0.0])  # farthest from the demonstrated state
    assert res.info["fallback"] == "farthest from the demonstrations"
    for bad in (-0.1, float("nan"), "0.1"):
        with pytest.raises(InvalidInputError, match="reach"):
            make_strategy("visits", reach=bad)
    with pytest.raises(InvalidInputError, match="novelty"):
        make_strategy("visits", novelty=1)


def test_visits_novelty_scales_each_count_by_the_distance_to_the_demonstrations():
    from dataclasses import replace

    fails = lambda x: x[0] > 0.45  # noqa: E731
    demo = np.array([[1.0, 0.0], [0.7, 0.7]])
    ctx, C = _grid_context(fails, demo)
    ctx = replace(ctx, model=_Lines(fails, [1.0, 0.0]))
    plain = make_strategy("visits", radius=0.0, fallbacks=len(C), novelty=False).query(ctx, k=1)
    novel = make_strategy("visits", radius=0.0, fallbacks=len(C)).query(ctx, k=1)
    count = {tuple(x): s for x, s in zip(plain.queries, plain.scores)}
    for x, s in zip(novel.queries, novel.scores):
        assert s == pytest.approx(count[tuple(x)] * np.min(np.linalg.norm(demo - x, axis=1)), abs=1e-12)
    assert tuple(novel.queries[0]) != (1.0, 0.0)  # the sink is demonstrated: it scores 0 now


def test_stalled_is_the_first_run_of_patience_rounds_without_a_new_maximum():
    from planner.strategies.staged import stalled

    rng = np.random.default_rng(0)
    for _ in range(300):
        m = rng.integers(0, 5, size=int(rng.integers(0, 9))) / 4
        p = int(rng.integers(1, 4))
        # brute force: count the rounds since the last new maximum, round by round
        best, since, expect = -np.inf, 0, False
        for v in m:
            since = 0 if v > best else since + 1
            best = max(best, v)
            expect |= since >= p
        assert stalled(m, p) == expect, (m, p)


def test_staged_switches_once_the_monitor_stalls_and_stays_switched(monkeypatch):
    from dataclasses import replace

    ctx, C = _grid_context(lambda x: x[0] > 0.45)
    staged = make_strategy("staged", patience=2, fallbacks=0)

    class Paths(_Verdicts):
        def simulate(self, policy, starts, *, record=False):
            out = super().simulate(policy, starts)
            out.paths = [np.array([x]) for x in starts]
            return out

    class Flat:  # the epistemic entropy of a path = the start's first coordinate (the rule ranks by it)
        def condition(self, X):
            from types import SimpleNamespace
            return SimpleNamespace(moment_matched=lambda kind: SimpleNamespace(x=X[:, 0]))

    import planner.strategies.rollout_uncertainty as ru

    ctx = replace(ctx, model=Paths(ctx.model.fails), policy=Flat())
    monkeypatch.setattr(ru, "renyi2", lambda g: g.x)
    for monitor, stage in (((), "frontier"), ((0.4, 0.5, 0.5), "frontier"), ((0.4, 0.5, 0.5, 0.45), "rollout_uncertainty"),
                           ((0.4, 0.5, 0.5, 0.45, 0.9), "rollout_uncertainty")):
        res = staged.query(replace(ctx, monitor=monitor), k=1)
        assert res.info["stage"] == stage
        assert res.queries[0][0] == (0.5 if stage == "frontier" else 1.0)  # nearest the basin / most uncertain
    with pytest.raises(InvalidInputError, match="patience"):
        make_strategy("staged", patience=0)


def test_a_random_layout_whose_data_covariance_is_singular_now_fits():
    """Found by hypothesis (seed 1717): the two demonstrations' joint data lie on a 3-D subspace, so
    sklearn's default Wishart scale (their covariance) is singular and an almost empty component
    kept it whatever reg_covar was; the retry now also regularises that scale (models.BGMMPolicy)."""
    task = _random_task(1717)
    learner, res = _queries(task, "random", k=2, seed=1717 % 7)
    data = np.hstack(learner._data())
    assert np.linalg.eigvalsh(np.cov(data.T))[0] < 1e-12  # the degenerate case itself
    assert learner.policy.reg_covar_used_ > learner.policy.reg_covar
    assert all(_feasible(task, x) for x in res.queries)

"""The active-learning loop: its settings' checks, batches, the stopping rule, the auto stabiliser and the monitor trace."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InvalidInputError
from planner.loop import ActiveLearner
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task


def test_bad_loop_settings_are_named():
    task = load_task("reach2d")
    with pytest.raises(InvalidInputError, match="batch"):
        ActiveLearner(Point2DWorld(task), strategy="random", batch=0)
    with pytest.raises(InvalidInputError, match="stabilizer"):
        ActiveLearner(Point2DWorld(task), strategy="random", stabilizer="tight")


def test_a_strategy_that_needs_a_model_is_refused_without_one():
    task = load_task("reach2d")

    class NoModel(Point2DWorld):
        planning_model = None

    with pytest.raises(InvalidInputError, match="needs the task's planning model"):
        ActiveLearner(NoModel(task), strategy="coverage")
    from planner.loop import default_strategy

    assert default_strategy(NoModel(task)) == "random" and default_strategy(Point2DWorld(task)) == "visits"


def test_batch_demonstrates_k_distinct_queries_per_round():
    task = load_task("reach2d")
    learner = ActiveLearner(Point2DWorld(task), strategy="coverage", batch=3, monitor_q=False,
                            strategy_options={"n_candidates": 80}, evaluate=lambda p: 0.0, monitor_starts=20)
    hist = learner.run(1)
    assert hist[0].n_demos == 2 and hist[1].n_demos == 5 and len(hist[0].queries) == 3
    assert len({tuple(q) for q in hist[0].queries}) == 3


def test_until_stops_at_the_first_round_whose_rule_holds():
    task = load_task("reach2d")
    learner = ActiveLearner(Point2DWorld(task), strategy="random", monitor_q=False, stop_at=0.01,
                            evaluate=lambda p: 0.0, monitor_starts=20)
    hist = learner.run(5, until=True)
    assert len(hist) == 1 and hist[0].would_stop and len(learner.demonstrations) == 2


@pytest.mark.parametrize("layout", ["reach2d", "reach2d_maze"])
def test_auto_stabilizer_keeps_the_tracker_the_planning_model_prefers(layout):
    """``auto``: of the candidates within two binomial SE (at least one monitor start) of the best predicted
    success, the one that reaches the goal from the most demonstrations' starts and then reproduces the
    demonstrations best; each computed here from the candidates' definitions, with the goal ball."""
    from models import ProductOfExperts
    from models.poe import CalibratedTracker
    from planner.fidelity import path_distance
    from models.local_tracker import LocalTracker
    from planner.kinds import LOCAL_INFLATION, SLOPE_FACTORS

    task = load_task(layout)
    learner = ActiveLearner(Point2DWorld(task), strategy="random", seed=0, monitor_q=False)
    states, actions = learner._data()
    base = learner.world.stabilizer()
    trackers = {"calibrated": CalibratedTracker(base).fit(states, actions)}
    trackers.update({name: CalibratedTracker(base, anchor="floor", slope_factor=SLOPE_FACTORS[name]).fit(states, actions)
                     for name in ("goal-anchored", "goal-anchored-loose")})
    trackers["goal-anchored-local"] = LocalTracker(trackers["goal-anchored"], learner.policy.predictive_.locations[:, :2],
                                                   learner.policy.predictive_.scales[:, :2, :2], LOCAL_INFLATION)
    trackers["fixed"] = base
    rates, errors, reached = {}, {}, {}
    starts = np.array([d.start for d in learner.demonstrations])
    for name, tracker in trackers.items():
        poe = ProductOfExperts(learner.policy, tracker, goal_ball=learner.goal_ball)
        rates[name] = float(np.mean(learner.model.simulate(poe, learner.monitor).success))
        out = learner.model.simulate(poe, starts, record=True)
        errors[name] = np.mean([path_distance(p, d.states) for p, d in zip(out.paths, learner.demonstrations)])
        reached[name] = float(np.mean(out.success))
    faithful = [k for k in trackers if errors[k] <= 2.0 * min(errors.values()) + 1e-12]
    n, top = len(learner.monitor), max(rates[k] for k in faithful)
    kept = [k for k in faithful if rates[k] >= top - max(1.0 / n, 2 * np.sqrt(top * (1 - top) / n)) - 1e-12]
    best = min(kept, key=lambda k: (-reached[k], errors[k], kept.index(k)))
    assert learner.stabilizer_used == best
    assert learner.predicted_success() == pytest.approx(rates[best], abs=0.0)  # the monitor is the chosen one
    assert learner.reproduction_error() == pytest.approx(errors[best], rel=1e-12)
    rec = learner.round(0, demonstrate=False)
    assert rec.stabilizer == best and rec.predicted_success == rates[best]
    for fixed_choice in ("calibrated", "goal-anchored-loose", "fixed"):
        other = ActiveLearner(Point2DWorld(task), strategy="random", seed=0, monitor_q=False, stabilizer=fixed_choice)
        assert other.stabilizer_used == fixed_choice
        assert other.predicted_success() == pytest.approx(rates[fixed_choice], abs=0.0)
    mid = ActiveLearner(Point2DWorld(task), strategy="random", seed=0, monitor_q=False, stabilizer="goal-anchored-mid")
    assert mid.stabilizer_used == "goal-anchored-mid"
    assert mid.tracker.slope_ == pytest.approx(SLOPE_FACTORS["goal-anchored-mid"] * trackers["goal-anchored"].slope_)


def test_auto_stabilizer_rule_on_given_rates_and_errors():
    """No candidate reproducing more than FIDELITY_GUARD times worse than the best; of the rest, within two
    binomial SE (at least one start) of the best predicted success, the most demonstrations' starts reached,
    then the smallest reproduction error; every candidate's product carries the goal ball."""
    from planner.fidelity import Reproduction
    from planner.kinds import FIDELITY_GUARD, auto_stabilizer

    assert FIDELITY_GUARD == 2.0  # the numbers below are chosen round it
    trackers = {"a": "ta", "b": "tb", "c": "tc", "d": "td"}
    monitor = {"ta": 0.9, "tb": 0.85, "tc": 0.5, "td": 0.88}

    def rep(error, *reached):
        return Reproduction(np.array([error, error]), np.array(reached))

    repro = {"ta": rep(0.2, True, True), "tb": rep(0.12, True, False), "tc": rep(0.11, True, True),
             "td": rep(0.15, True, True)}
    asked, balls = [], []
    ball = object()

    def fidelity(poe):
        asked.append(poe.tracker)
        return repro[poe.tracker]

    def success(poe):
        balls.append(poe.goal_ball)
        return monitor[poe.tracker]

    # 10 starts: 2 SE of 0.9 is 0.19, so a, b and d are kept; b misses a goal, d reproduces better than a
    name, rates, kept = auto_stabilizer(None, trackers, success, fidelity, n_starts=10, goal_ball=ball)
    assert name == "d" and rates == {"a": 0.9, "b": 0.85, "c": 0.5, "d": 0.88} and set(kept) == {"a", "b", "d"}
    assert sorted(asked) == ["ta", "tb", "tc", "td"] and balls == [ball] * 4
    # 10,000 starts: 2 SE is 0.006, only a is kept
    name, _, kept = auto_stabilizer(None, trackers, success, fidelity, n_starts=10_000)
    assert name == "a" and set(kept) == {"a"}
    # a perfect best: the margin is one start's worth
    perfect = {"ta": 1.0, "tb": 0.5, "tc": 0.5, "td": 0.95}
    name, _, kept = auto_stabilizer(None, trackers, lambda poe: perfect[poe.tracker], fidelity, n_starts=10)
    assert name == "d" and set(kept) == {"a", "d"}
    name, _, kept = auto_stabilizer(None, trackers, lambda poe: perfect[poe.tracker], fidelity, n_starts=100)
    assert name == "a" and set(kept) == {"a"}
    # the guard: d predicts the most success but reproduces more than twice as badly as c
    repro["td"] = rep(0.23, True, True)
    monitor["td"] = 0.99
    name, _, kept = auto_stabilizer(None, trackers, success, fidelity, n_starts=10)
    assert name == "a" and set(kept) == {"a", "b"}
    repro["td"] = rep(0.22, True, True)  # exactly twice: kept, and the best predicted success
    name, _, kept = auto_stabilizer(None, trackers, success, fidelity, n_starts=10_000)
    assert name == "d"
    name, _, kept = auto_stabilizer(None, trackers, success, None, n_starts=10_000)
    assert name == "d" and kept == {}


def test_the_loose_tracker_is_the_goal_anchored_one_with_its_slope_scaled():
    from models.poe import CalibratedTracker, LinearTracker

    rng = np.random.default_rng(0)
    x, u = rng.normal(size=(40, 2)), rng.normal(size=(40, 2))
    base = LinearTracker(np.zeros(2), 0.1)
    tight = CalibratedTracker(base, anchor="floor").fit(x, u)
    loose = CalibratedTracker(base, anchor="floor", slope_factor=4.0).fit(x, u)
    assert loose.slope_ == pytest.approx(4.0 * tight.slope_) and loose.offset_ == tight.offset_
    assert np.allclose(loose.covariance_at(np.zeros(2)), tight.covariance_at(np.zeros(2)))  # as tight at the goal
    for bad in (0.5, float("nan"), True):
        with pytest.raises(InvalidInputError, match="slope_factor"):
            CalibratedTracker(base, slope_factor=bad)


def test_the_monitor_trace_is_kept_across_a_restore():
    task = load_task("reach2d")
    learner = ActiveLearner(Point2DWorld(task), strategy="staged", seed=0, monitor_q=False, monitor_starts=40,
                            strategy_options={"n_candidates": 40})
    rec = learner.round(0, demonstrate=True)
    assert learner.monitor_trace == [rec.predicted_success]
    assert learner.context(None).monitor == (rec.predicted_success,)
    other = ActiveLearner(Point2DWorld(task), strategy="staged", seed=0, monitor_q=False, monitor_starts=40)
    other.restore(learner.state())
    assert other.monitor_trace == learner.monitor_trace

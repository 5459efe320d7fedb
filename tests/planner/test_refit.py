"""A refit from several BGMM initialisations keeps the fit the monitor predicts best."""

from __future__ import annotations

import json

import numpy as np
import pytest

from models import BGMMPolicy, ProductOfExperts
from models.errors import InvalidInputError
from planner.kinds import executed_tracker
from planner.loop import ActiveLearner
from planner.refit import fit_random_states, refit
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task


def _data(seed=0, n=120):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, size=(n, 2))
    return x, -x + 0.1 * rng.normal(size=x.shape)


def test_fit_random_states_start_with_the_seed_and_are_distinct_and_repeatable():
    assert fit_random_states(7, 1) == [7]
    states = fit_random_states(7, 5)
    assert states[0] == 7 and len(set(states)) == 5 and states == fit_random_states(7, 5)
    assert all(0 <= s < 2**32 for s in states)
    assert fit_random_states(8, 5)[1:] != states[1:]


def test_refit_keeps_the_best_monitored_fit_in_the_policy_object_earliest_on_ties():
    X, U = _data()
    states = fit_random_states(0, 4)
    score = dict(zip(states, (0.2, 0.7, 0.5, 0.7)))  # states[1] and states[3] tie: the earlier is kept
    seen = []

    def choose(policy):
        seen.append(policy.random_state)
        return "fixed", "tracker", {"fixed": score[policy.random_state]}, {}

    policy = BGMMPolicy(5, random_state=0)
    out = refit(policy, states, X, U, choose, monitor=None)
    assert seen == states
    assert out.monitor == 0.7 and out.stabilizer == "fixed" and policy.random_state == states[1]
    fresh = BGMMPolicy(5, random_state=states[1]).fit(X, U)  # the kept fit is that seed's fit exactly
    grid = np.random.default_rng(1).uniform(-1, 1, size=(50, 2))
    np.testing.assert_allclose(policy.predict(grid), fresh.predict(grid), rtol=0, atol=1e-12)


def test_refit_measures_the_monitor_itself_when_the_tracker_choice_did_not():
    X, U = _data()
    states = fit_random_states(3, 3)
    calls = []

    def monitor(poe):
        assert isinstance(poe, ProductOfExperts)
        calls.append(poe.policy.random_state)
        return {states[0]: 0.1, states[1]: 0.3, states[2]: 0.9}[poe.policy.random_state]

    from models.poe import LinearTracker

    tracker = LinearTracker(np.zeros(2), 0.1)
    policy = BGMMPolicy(5, random_state=3)
    out = refit(policy, states, X, U, lambda p: ("fixed", tracker, {}, {}), monitor)
    assert calls == states and out.monitor == 0.9 and policy.random_state == states[2]
    single = refit(BGMMPolicy(5, random_state=3), [3], X, U, lambda p: ("fixed", tracker, {}, {}), monitor)
    assert single.monitor is None and calls == states  # one fit: nothing to choose, no monitor run


def test_the_learner_keeps_the_seed_whose_executed_policy_the_monitor_predicts_best():
    task = load_task("reach2d_maze")
    learner = ActiveLearner(Point2DWorld(task), strategy="random", seed=0, fit_seeds=3, monitor_starts=60,
                            evaluate=lambda p: 0.0)
    states, actions = learner._data()
    rates = {}
    for r in fit_random_states(0, 3):  # brute force: each seed's fit and its own auto tracker choice
        policy = BGMMPolicy(learner.policy.n_components, random_state=r).fit(states, actions)
        name, tracker, _, _ = executed_tracker("auto", learner._base_tracker, learner.world.defaults, states, actions,
                                               (policy, learner._monitor_success, learner._reproduction_of,
                                                len(learner.monitor), learner.goal_ball))
        rates[r] = (learner._monitor_success(ProductOfExperts(policy, tracker, goal_ball=learner.goal_ball)), name)
    best = max(rates, key=lambda r: (rates[r][0], -list(rates).index(r)))
    assert learner.policy.random_state == best
    assert learner.predicted_success() == rates[best][0] and learner.stabilizer_used == rates[best][1]
    assert learner.predicted_success() == max(v[0] for v in rates.values())
    with pytest.raises(InvalidInputError, match="fit_seeds"):
        ActiveLearner(Point2DWorld(task), strategy="random", fit_seeds=0)


def test_a_warm_start_from_a_fit_of_the_same_data_repeats_it_and_bad_inits_are_refused():
    X, U = _data()
    first = BGMMPolicy(5, random_state=0).fit(X, U)
    again = BGMMPolicy(5, random_state=9).fit(X, U, init=first)  # the seed does not enter a warm start
    grid = np.random.default_rng(1).uniform(-1, 1, size=(50, 2))
    assert again.bgmm_.n_iter_ <= 2  # EM starts at the converged posterior: one or two more steps
    np.testing.assert_allclose(again.predict(grid), first.predict(grid), rtol=0, atol=1e-3)  # actions ~ 1
    X2, U2 = _data(seed=1, n=40)  # one more "demonstration": the warm fit starts from the last partition
    grown = BGMMPolicy(5, random_state=0).fit(np.r_[X, X2], np.r_[U, U2], init=first)
    assert grown.n_samples_ == 160 and np.all(np.isfinite(grown.predict(grid)))
    for bad, match in ((BGMMPolicy(5), "fitted"), ("policy", "fitted"), (BGMMPolicy(4).fit(X, U), "4 components"),
                       (BGMMPolicy(5).fit(X, U[:, :1]), "1 actions")):
        with pytest.raises(InvalidInputError, match=match):
            BGMMPolicy(5).fit(X, U, init=bad)


def test_refit_keeps_the_warm_start_only_when_the_monitor_predicts_it_strictly_better():
    X, U = _data()
    previous = BGMMPolicy(5, random_state=4).fit(X[:80], U[:80])
    states = fit_random_states(0, 2)
    for warm_rate, want_warm in ((0.9, True), (0.7, False)):  # a tie keeps the earlier, fresh fit
        seen = []

        def choose(policy):
            warm = bool(policy.bgmm_.warm_start)
            seen.append(warm)
            return "fixed", "tracker", {"fixed": warm_rate if warm else (0.7 if policy.random_state == states[0]
                                                                            else 0.5)}, {}

        policy = BGMMPolicy(5, random_state=0)
        out = refit(policy, states, X, U, choose, monitor=None, previous=previous)
        assert seen == [False, False, True] and bool(policy.bgmm_.warm_start) is want_warm
        assert out.monitor == max(0.7, warm_rate)
    # one seed and a previous fit: still two candidates
    seen.clear()
    refit(BGMMPolicy(5, random_state=0), [0], X, U, choose, monitor=None, previous=previous)
    assert seen == [False, True]


def test_a_learner_continued_from_its_state_repeats_the_chain_of_warm_fits_bit_for_bit():
    task = load_task("reach2d_maze")  # where the first refit keeps its warm-started fit
    kw = dict(strategy="random", seed=0, fit_warm=True, monitor_starts=30, evaluate=lambda p: 0.0)
    world = Point2DWorld(task)
    a = ActiveLearner(world, **kw)
    assert a.fit_warm and a.warm_start(*a._data()) is None  # the first fit: nothing to start from
    grid = np.random.default_rng(2).uniform(-1, 1, size=(20, 2))
    starts = a._random_starts(np.random.default_rng(5), 2)
    a.add_demonstrations([world.demonstrate(starts[0])])
    assert a.policy.bgmm_.warm_start  # the kept fit is the warm-started one
    first = a.policy.predict(grid)
    state = json.loads(json.dumps(a.state()))  # through JSON, as a session stores it
    assert state["fit_warm"]["warm_start"] is not None
    b = ActiveLearner(Point2DWorld(task), demonstrations=list(a.demonstrations), warm_fit=state["fit_warm"], **kw)
    b.restore(state)
    np.testing.assert_array_equal(b.policy.predict(grid), first)
    assert b.stabilizer_used == a.stabilizer_used
    demo = world.demonstrate(starts[1])
    a.add_demonstrations([demo])
    b.add_demonstrations([demo])
    np.testing.assert_array_equal(b.policy.predict(grid), a.policy.predict(grid))
    # a continued learner built without the chain fits differently: its restore is refused by name
    c = ActiveLearner(Point2DWorld(task), demonstrations=list(b.demonstrations[:-1]), **kw)
    assert not np.array_equal(c.policy.predict(grid), first)
    with pytest.raises(InvalidInputError, match="warm_fit"):
        c.restore(state)
    assert ActiveLearner(Point2DWorld(task), strategy="random", seed=0, monitor_starts=30).fit_warm is False
    with pytest.raises(InvalidInputError, match="fit_warm"):
        ActiveLearner(Point2DWorld(task), strategy="random", fit_warm=1)
    with pytest.raises(InvalidInputError, match="needs fit_warm"):
        ActiveLearner(Point2DWorld(task), strategy="random", warm_fit=state["fit_warm"])
    with pytest.raises(InvalidInputError, match="keys kept, data, warm_start"):
        ActiveLearner(Point2DWorld(task), **(kw | {"warm_fit": {"kept": None}}))

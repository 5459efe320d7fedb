"""The loop builds the query planner only for a strategy that reads its result."""

from __future__ import annotations

import pytest

from models.errors import SolverError
from planner.loop import ActiveLearner
from planner.query import QueryPlanner
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task

FAST = dict(n_components=8, q_components=3, monitor_starts=20)


def _failing_plan(*args, **kwargs):
    raise SolverError("IPOPT failed (injected)")


def test_a_strategy_that_does_not_read_the_planner_never_builds_or_meets_it(monkeypatch):
    monkeypatch.setattr(QueryPlanner, "plan", _failing_plan)
    learner = ActiveLearner(Point2DWorld(load_task("reach2d")), strategy="random", **FAST)
    history = learner.run(1)
    assert learner._planner is None and not learner.results  # never built
    assert all(r.q_entropy is None and r.log_target is None for r in history)
    assert history[-1].n_demos == 3


def test_a_strategy_that_reads_the_planner_gets_its_failure_as_a_clear_error(monkeypatch):
    monkeypatch.setattr(QueryPlanner, "plan", _failing_plan)
    learner = ActiveLearner(Point2DWorld(load_task("reach2d")), strategy="paper", **FAST)
    with pytest.raises(SolverError, match="injected"):
        learner.run(1)

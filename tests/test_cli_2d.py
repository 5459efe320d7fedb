"""The run_queries CLI and the active-learning loop on the 2D task."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import run_queries
from planner.strategies import DEFAULT_STRATEGY
from planner.loop import ActiveLearner
from robot.point2d.world import Point2DWorld
from robot.tasks import load_task

HISTORY_KEYS = {"iteration", "n_demos", "query", "q_entropy", "marginal_entropy", "success_rate", "seconds"}

FULL = os.environ.get("ACTIVE_BGMM_FULL") == "1"


@pytest.fixture(scope="module")
def two_rounds(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "both"
    status = run_queries.main(["--iterations", "2", "--strategy", "both", "--out", str(out), "--no-progress", "--no-figures"])
    return status, out


def test_two_round_loop_writes_a_consistent_history_for_both_strategies(two_rounds):
    status, out = two_rounds
    assert status == 0
    history = json.loads((out / "history.json").read_text())
    assert {r["strategy"] for r in history} == {DEFAULT_STRATEGY, "random"}  # "both": the default and random
    for strategy in (DEFAULT_STRATEGY, "random"):
        rows = [r for r in history if r["strategy"] == strategy]
        assert [r["iteration"] for r in rows] == [0, 1, 2]
        assert [r["n_demos"] for r in rows] == [2, 3, 4]
        for r in rows:
            assert HISTORY_KEYS <= set(r)
            assert 0.0 <= r["success_rate"] <= 1.0
            # neither strategy reads the query planner's result, so no round builds or runs it
            assert r["q_entropy"] is None and r["log_target"] is None
            assert np.isfinite(r["marginal_entropy"]) and r["seconds"] > 0
        assert all(len(r["query"]) == 2 for r in rows[:2])
    summary = json.loads((out / "queries.json").read_text())
    assert len(summary["runs"]) == 2 and all(len(run["rounds"]) == 3 for run in summary["runs"])
    # the demonstrated query is the strategy's first query (or a recorded fallback); no planner ran
    for run in summary["runs"]:
        for rnd, row in zip(run["rounds"], run["history"]):
            assert rnd["planner"] is None
            if row["query"] is not None and not row["notes"]:
                assert row["query"] == rnd["queries"][0]["x"]


def test_queried_points_are_feasible_and_different_between_strategies(two_rounds):
    _, out = two_rounds
    task = load_task("reach2d")
    history = json.loads((out / "history.json").read_text())
    for r in history:
        if r["query"] is not None:
            assert task.is_free(np.array(r["query"]), task.query_margin)
    act = [r["query"] for r in history if r["strategy"] == DEFAULT_STRATEGY and r["query"]]
    rnd = [r["query"] for r in history if r["strategy"] == "random" and r["query"]]
    assert act != rnd


def test_same_seed_gives_the_same_queries():
    task = load_task("reach2d")
    runs = []
    for _ in range(2):
        learner = ActiveLearner(Point2DWorld(task, seed=3), strategy="active", seed=3)
        runs.append([r.query for r in learner.run(1)])
    assert runs[0] == runs[1]
    assert runs[0][0] is not None


def test_default_run_prints_a_table_and_writes_files(tmp_path, capsys):
    out = tmp_path / "default"
    assert run_queries.main(["--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"next queries of strategy {DEFAULT_STRATEGY}" in text and "H2(q)" not in text
    summary = json.loads((out / "queries.json").read_text())
    rnd = summary["runs"][0]["rounds"][0]
    assert rnd["planner"] is None and len(rnd["queries"][0]["x"]) == 2 and np.isfinite(rnd["queries"][0]["score"])
    for name in ("uncertainty_maps.png", "rollouts.png"):
        assert (out / name).stat().st_size > 10_000
    assert not (out / "target_q.png").exists()  # no query planner ran


def test_the_papers_rule_prints_the_planners_candidates(tmp_path, capsys):
    out = tmp_path / "paper"
    assert run_queries.main(["--out", str(out), "--no-progress", "--strategy", "paper"]) == 0
    text = capsys.readouterr().out
    assert "log p̃(x)" in text and "H2(q)" in text and "timings" in text
    rnd = json.loads((out / "queries.json").read_text())["runs"][0]["rounds"][0]
    c = rnd["planner"]["candidates"][0]
    assert len(c["x"]) == 2 and c["status"] == "Solve_Succeeded"
    assert rnd["queries"][0]["x"] == c["x"]  # the paper's query is the planner's best candidate
    assert (out / "target_q.png").stat().st_size > 10_000


def test_json_flag_prints_the_result(tmp_path, capsys):
    assert run_queries.main(["--out", str(tmp_path / "j"), "--json", "--no-figures", "--n-queries", "2"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["task"] == "reach2d" and len(d["runs"][0]["rounds"][0]["queries"]) == 2


def test_bad_input_gives_a_clear_error_and_keeps_existing_results(tmp_path, capsys):
    assert run_queries.main(["--task", "no_such_task", "--out", str(tmp_path / "x")]) == 2
    assert "no_such_task" in capsys.readouterr().err
    full = tmp_path / "full"
    full.mkdir()
    (full / "history.json").write_text("[1]")
    assert run_queries.main(["--out", str(full)]) == 2
    assert "already holds results" in capsys.readouterr().err
    assert (full / "history.json").read_text() == "[1]"
    assert run_queries.main(["--iterations", "-1", "--out", str(tmp_path / "y")]) == 2
    assert run_queries.main(["--jobs", "0", "--out", str(tmp_path / "z")]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_unknown_key_in_a_user_task_is_named(tmp_path, capsys):
    path = tmp_path / "t.toml"
    path.write_text('name = "t"\nkind = "point2d"\ndt = 0.05\ncolour = "red"\n')
    assert run_queries.main(["--task", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "colour" in capsys.readouterr().err


@pytest.mark.slow
def test_active_learning_experiment_reduced(tmp_path):
    """The README experiment (10 rounds x 5 repeats with ACTIVE_BGMM_FULL=1); CI runs 1 round x 2 repeats."""
    iterations, repeats = (10, 5) if FULL else (1, 2)
    out = tmp_path / "exp"
    status = run_queries.main(
        ["--iterations", str(iterations), "--repeats", str(repeats), "--strategy", "both", "--out", str(out), "--no-progress"]
    )
    assert status == 0
    history = json.loads((out / "history.json").read_text())
    assert len(history) == 2 * repeats * (iterations + 1)
    assert (out / "entropy.png").stat().st_size > 10_000


def test_a_query_the_teacher_cannot_serve_is_noted_and_the_next_one_offered():
    """The first query fails in the teacher (simulated by refusing it); the next-ranked one is used."""
    from robot.errors import DemonstrationError

    class RefusingFirst(Point2DWorld):
        refused = None

        def demonstrate(self, start):
            if self.refused is None and len(getattr(self, "_served", [])) >= 2:  # after the initial demos
                self.refused = np.asarray(start).tolist()
                raise DemonstrationError("teacher refused this start")
            self._served = getattr(self, "_served", []) + [start]
            return super().demonstrate(start)

    world = RefusingFirst(load_task("reach2d"))
    learner = ActiveLearner(world, strategy="active", seed=0)
    rec = learner.run(1)[0]
    assert rec.notes and rec.notes[0]["rejected"] == "teacher refused this start"
    assert rec.notes[0]["query"] == world.refused
    assert rec.query is not None and rec.query != world.refused
    assert rec.query in [list(c.x) for c in learner.results[0].candidates]


@pytest.mark.parametrize("args, message", [
    (["--strategy", "bogus"], "unknown strategy 'bogus'"),
    (["--strategy", ","], "--strategy: needs at least one strategy name"),
    (["--batch", "0"], "--batch must be in [1, 100], got 0"),
    (["--stop-at", "1.5"], "--stop-at must be in (0, 1]"),
    (["--prune-dof", "-1"], "--prune-dof must be in [0, 1e+06], got -1.0"),
])
def test_bad_strategy_options_are_named(tmp_path, capsys, args, message):
    assert run_queries.main(args + ["--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


def test_a_simulated_run_of_a_task_without_starts_stops_before_making_a_folder(tmp_path, capsys):
    path = tmp_path / "recorded.toml"
    path.write_text('name = "rec"\nkind = "point2d"\ndt = 0.05\n[region]\nlow = [-1.0, -1.0]\nhigh = [1.0, 1.0]\n'
                    '[goal]\nposition = [0.8, 0.0]\ntolerance = 0.05\n')
    assert run_queries.main(["--task", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert ("task 'rec' has no [demonstrations] starts: a simulated run needs them (a session takes recorded "
            "demonstrations instead)") in capsys.readouterr().err
    assert not (tmp_path / "o").exists()

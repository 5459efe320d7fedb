"""Teaching sessions: demonstration files, the Session round trip, and SIGKILL at random moments."""

from __future__ import annotations

import json
import os
import random
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from robot.errors import DemonstrationFileError, SessionError, TaskError
from planner.loop import ActiveLearner
from robot.point2d import figures
from robot.point2d.world import Point2DWorld
from robot.session import Session, SessionSettings
from robot.session.demo_bytes import csv_bytes, npz_bytes
from robot.session.demo_files import DemonstrationReader, read_demonstrations
from robot.tasks import load_task
from robot.tasks.loader import task_from_dict

FAST = dict(n_components=8, q_components=3)
FULL = os.environ.get("ACTIVE_BGMM_FULL") == "1"


@pytest.fixture(scope="module")
def task():
    return load_task("reach2d")


@pytest.fixture(scope="module")
def simulated(task):
    """One simulated round with small models: its demonstrations and its two queries."""
    learner = ActiveLearner(Point2DWorld(task, seed=0), strategy="coverage", seed=0, n_queries=3, **FAST)
    history = learner.run(1)
    return learner, [r.query for r in history]


def _line(states, i):
    return states[i].tolist()


# ----------------------------------------------------------------------------- files


def test_csv_and_npz_read_back_exactly(tmp_path, task, simulated):
    learner, _ = simulated
    d = learner.demonstrations[0]
    (tmp_path / "a.csv").write_bytes(csv_bytes(d.states, d.actions))
    (tmp_path / "b.npz").write_bytes(npz_bytes(d.states, d.actions))
    reader = DemonstrationReader(task)
    for name in ("a.csv", "b.npz"):
        rec = reader.read(tmp_path / name)
        assert np.array_equal(rec.demonstration.states, d.states) and np.array_equal(rec.demonstration.actions, d.actions)


def test_actions_from_times_are_forward_differences(tmp_path, task):
    x = np.array([[-0.9, 0.0], [-0.8, 0.1], [-0.6, 0.1]])
    t = np.array([0.0, 0.1, 0.3])
    np.savez(tmp_path / "t.npz", states=x, t=t)
    u = DemonstrationReader(task).read(tmp_path / "t.npz").demonstration.actions
    assert np.allclose(u, [[1.0, 1.0], [1.0, 0.0], [1.0, 0.0]])  # (x1-x0)/0.1, (x2-x1)/0.2, last repeated
    (tmp_path / "c.csv").write_text("t,x0,x1\n0,-0.9,0\n0.1,-0.8,0.1\n0.3,-0.6,0.1\n")
    assert np.allclose(DemonstrationReader(task).read(tmp_path / "c.csv").demonstration.actions, u)


@pytest.mark.parametrize("text, message", [
    ("x0,x1,u0,u1\n-0.9,0,1,0\nnan,0,1,0\n", "row 1 (line 3): non-finite state"),
    ("x0,x1,x2,u0,u1\n-0.9,0,0,1,0\n", "line 1: header 'x0,x1,x2,u0,u1' does not fit"),
    ("x0,x1,u0,u1\n-0.9,0,1,0\n", "1 sample(s); a demonstration needs at least 2"),
    ("t,x0,x1\n0,-0.9,0\n0.1,-0.8,0\n0.1,-0.7,0\n", "row 2 (line 4): time 0.1 does not increase"),
    ("x0,x1,u0,u1\n-0.9,0,1,0\n-1.5,0,1,0\n", "row 1 (line 3): state [-1.5, 0.0] is outside the region"),
    ("x0,x1,u0,u1\n-0.9,0,1,0\n-0.3,0.45,1,0\n", "row 1 (line 3): state [-0.3, 0.45] is inside an obstacle"),
    ("x0,x1,u0,u1\n-0.9,0,1,0\n-0.8,zero,1,0\n", "row 1 (line 3), column 'x1': not a number"),
    ("x0,x1,u0,u1\n-0.9,0,1\n", "row 0 (line 2): 3 values, the header has 4"),
    ("", "empty file"),
])
def test_every_bad_csv_names_the_file_and_row(tmp_path, task, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DemonstrationFileError) as e:
        DemonstrationReader(task).read(path)
    assert str(e.value).startswith(str(path)) and message in str(e.value)


def test_bad_npz_files_and_duplicates(tmp_path, task):
    np.savez(tmp_path / "a.npz", states=np.zeros((3, 3)), actions=np.zeros((3, 2)))
    with pytest.raises(DemonstrationFileError, match="states have dimension 3, task 'reach2d' needs 2"):
        read_demonstrations(tmp_path / "a.npz", task)
    np.savez(tmp_path / "b.npz", states=np.zeros((3, 2)))
    with pytest.raises(DemonstrationFileError, match="needs exactly one of 'actions', 't' or 'dt'"):
        read_demonstrations(tmp_path / "b.npz", task)
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    with pytest.raises(DemonstrationFileError, match="c.npz: not a readable NPZ file"):
        read_demonstrations(tmp_path / "c.npz", task)
    (tmp_path / "d.csv").write_bytes(b"x0,x1,u0,u1\n\xff\xfe\n")
    with pytest.raises(DemonstrationFileError, match="d.csv: not UTF-8 text"):
        read_demonstrations(tmp_path / "d.csv", task)
    folder = tmp_path / "f"
    folder.mkdir()
    x = np.array([[-0.9, 0.0], [-0.8, 0.0]])
    for name in ("1.npz", "2.npz"):
        np.savez(folder / name, states=x, dt=0.1)  # |u| = 1, the rollout's speed limit
    with pytest.raises(DemonstrationFileError, match=r"2.npz: the same demonstration as .*1.npz"):
        read_demonstrations(folder, task)
    with pytest.raises(DemonstrationFileError, match="is a directory"):
        DemonstrationReader(task).read(folder)


# ----------------------------------------------------------------------------- session


def test_session_round_trip_reproduces_the_simulated_loop(tmp_path, simulated):
    """CSV and NPZ exports of the loop's own demonstrations: next, add, next give the loop's two queries."""
    learner, queries = simulated
    d0, d1, d2 = learner.demonstrations[:3]
    (tmp_path / "d0.csv").write_bytes(csv_bytes(d0.states, d0.actions))
    (tmp_path / "d1.npz").write_bytes(npz_bytes(d1.states, d1.actions))
    (tmp_path / "d2.csv").write_bytes(csv_bytes(d2.states, d2.actions))
    s = Session.create(tmp_path / "s", "reach2d", demos=[tmp_path / "d0.csv", tmp_path / "d1.npz"],
                       settings=SessionSettings(strategy="coverage", **FAST))
    first = s.next_queries(1, figure=False)
    assert list(first.queries[0]) == queries[0]
    added = Session.load(tmp_path / "s").add_files([tmp_path / "d2.csv"])
    assert added.n_demos == 3 and added.file == "demos/002.npz"
    second = Session.load(tmp_path / "s").next_queries(1, figure=True)
    assert list(second.queries[0]) == queries[1]
    assert (tmp_path / "s" / "rounds" / "001.png").stat().st_size > 5_000
    # the monitor's history (what `staged` switches on) is the loop's, round by round
    state = Session.load(tmp_path / "s").manifest["rounds"][-1]["state"]
    assert state["monitor_trace"] == pytest.approx(learner.monitor_trace[:2], abs=0.0)
    st = Session.load(tmp_path / "s").status()
    assert (st.rounds, st.demonstrations, st.strategy) == (2, 3, "coverage")
    assert st.predicted_success == second.predicted_success
    with pytest.raises(DemonstrationFileError, match="the same demonstration as demos/002.npz"):
        Session.load(tmp_path / "s").add_files([tmp_path / "d2.csv"])
    policy = json.loads(Session.load(tmp_path / "s").export_policy().read_text())
    assert policy["n_demos"] == 3 and np.isclose(sum(policy["predictive"]["weights"]), 1.0)


def test_a_session_with_warm_fits_repeats_the_simulated_loops_chain_of_fits(tmp_path):
    """With fit_warm every command continues the last round's chain of warm-started fits: the session asks
    for the loop's queries, round by round (on the maze, where the warm-started fits are kept)."""
    task = load_task("reach2d_maze")
    learner = ActiveLearner(Point2DWorld(task, seed=0), strategy="coverage", seed=0, n_queries=3, fit_warm=True,
                            **FAST)
    queries = [r.query for r in learner.run(2)]
    assert learner.policy.bgmm_.warm_start  # the last kept fit is a warm-started one
    demos = []
    for i, d in enumerate(learner.demonstrations):
        demos.append(tmp_path / f"d{i}.npz")
        demos[-1].write_bytes(npz_bytes(d.states, d.actions))
    n_init = len(learner.demonstrations) - 2
    Session.create(tmp_path / "s", "reach2d_maze", demos=demos[:n_init],
                       settings=SessionSettings(strategy="coverage", fit_warm=True, **FAST))
    for r in range(3):
        assert list(Session.load(tmp_path / "s").next_queries(1, figure=False).queries[0]) == queries[r], r
        if r < 2:
            Session.load(tmp_path / "s").add_files([demos[n_init + r]])
    assert "fit_warm" in Session.load(tmp_path / "s").manifest["rounds"][-1]["state"]
    # the export refits the last round's data: the chain's warm start of that round, the loop's fit exactly
    exported = json.loads(Session.load(tmp_path / "s").export_policy().read_text())
    assert np.array_equal(exported["predictive"]["locations"], learner.policy.predictive_.locations)


def test_add_demonstration_from_code_and_tampering_is_detected(tmp_path, simulated):
    learner, _ = simulated
    s = Session.create(tmp_path / "s", "reach2d", demonstrations=learner.demonstrations[:2],
                       settings=SessionSettings(**FAST))
    d = learner.demonstrations[2]
    r = s.add_demonstration(d.states, d.actions)
    assert r.n_demos == 3 and 0.0 <= r.predicted_success <= 1.0
    with pytest.raises(DemonstrationFileError, match="row 0: state"):
        s.add_demonstration(np.full((3, 2), 5.0), np.zeros((3, 2)))
    (tmp_path / "s" / "demos" / "001.npz").write_bytes(b"changed")
    with pytest.raises(SessionError, match="001.npz: changed since it was added"):
        Session.load(tmp_path / "s")
    with pytest.raises(SessionError, match="not a session"):
        Session.load(tmp_path)
    with pytest.raises(SessionError, match="already holds files"):
        Session.create(tmp_path / "s", "reach2d", demonstrations=learner.demonstrations[:2])


# ----------------------------------------------------------------------------- SIGKILL


ZYGOTE = r"""
import os, sys
from robot.session import Session
for line in sys.stdin:
    op, folder, *rest = line.split()
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            s = Session.load(folder)
            s.add_files(rest) if op == "add" else s.next_queries(1, figure=False, jobs=1)
        except BaseException:
            code = 3
        os._exit(code)
    print(pid, flush=True)
    _, status = os.waitpid(pid, 0)
    print("done", os.waitstatus_to_exitcode(status), flush=True)
"""


def _kill_rounds(folder, files, n_kills, rng, include_next):
    """A helper process (imports done, no threads) forks one ``add`` (or ``next``) at a time; each is
    SIGKILLed at a random moment of its measured duration, then the session is loaded and checked."""
    import subprocess
    import sys

    env = os.environ | {"PYTHONPATH": str(Path(__file__).resolve().parents[3]), "OPENBLAS_NUM_THREADS": "1"}
    zygote = subprocess.Popen([sys.executable, "-c", ZYGOTE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env=env)
    durations = {}
    kills = 0
    added = len(Session.load(folder).manifest["demonstrations"])
    pending = list(files)
    try:
        while kills < n_kills:
            op = "next" if include_next and rng.random() < 0.2 else "add"
            if op == "add" and not pending:
                break
            t0 = time.perf_counter()
            zygote.stdin.write(f"{op} {folder} {pending[0] if op == 'add' else ''}\n")
            zygote.stdin.flush()
            pid = int(zygote.stdout.readline())
            if op not in durations:  # first time: measure the operation, do not kill
                assert zygote.stdout.readline().split() == ["done", "0"]
                durations[op] = time.perf_counter() - t0
            else:
                time.sleep(rng.uniform(0.0, 1.1 * durations[op]))
                try:
                    os.kill(pid, signal.SIGKILL)
                    kills += 1
                except ProcessLookupError:
                    pass
                assert zygote.stdout.readline().startswith("done")
            s = Session.load(folder)  # loads, every listed file matches its hash
            m = s.manifest
            n = len(m["demonstrations"])
            assert n in (added, added + 1)
            digests = [e["digest"] for e in m["demonstrations"]]
            assert len(set(digests)) == len(digests)  # nothing duplicated
            if n == added + 1:
                pending.pop(0)
                added = n
            assert [r["index"] for r in m["rounds"]] == list(range(len(m["rounds"])))
    finally:
        zygote.stdin.close()
        zygote.wait(timeout=60)
    return kills, added


@pytest.mark.parametrize("n_kills, include_next", [
    pytest.param(3, False, id="reduced"),
    # the full form (60 kills, ~4 min): ACTIVE_BGMM_FULL=1
    pytest.param(60, True, id="full", marks=[pytest.mark.slow, pytest.mark.skipif(
        not FULL, reason="60 kills take minutes; ACTIVE_BGMM_FULL=1 runs them")]),
])
def test_sigkill_at_random_moments_loses_and_duplicates_nothing(tmp_path, simulated, n_kills, include_next):
    learner, _ = simulated
    pool = [learner.demonstrations[0]]
    rng0 = np.random.default_rng(1)
    for i in range(40):  # distinct valid demonstrations: the first one, shifted slightly
        d = learner.demonstrations[0]
        shift = np.array([0.0, rng0.uniform(-0.01, 0.01)])
        pool.append(type(d)(states=d.states + shift, actions=d.actions, start=d.start + shift, dt=d.dt, reached=d.reached))
    files = []
    for i, d in enumerate(pool[1:]):
        p = tmp_path / f"extra{i:02d}.npz"
        p.write_bytes(npz_bytes(d.states, d.actions))
        files.append(p)
    folder = tmp_path / "s"
    Session.create(folder, "reach2d", demonstrations=learner.demonstrations[:2], settings=SessionSettings(**FAST))
    kills, added = _kill_rounds(folder, files, n_kills, random.Random(0), include_next)
    assert kills >= min(n_kills, 3)
    s = Session.load(folder)
    listed = {e["file"] for e in s.manifest["demonstrations"]}
    assert len(s.demonstrations()) == added == len(listed)


# ----------------------------------------------------------------------------- a task of recorded demonstrations only


RECORDED_ONLY = """
name = "recorded"
kind = "point2d"
dt = 0.05
[region]
low  = [-1.0, -1.0]
high = [ 1.0,  1.0]
[goal]
position  = [0.8, 0.0]
tolerance = 0.05
[[obstacles]]
center    = [0.0, 0.6]
half_size = [0.1, 0.2]
"""


def _straight_demo(start, goal=(0.8, 0.0), speed=0.5, dt=0.05):
    """A recorded demonstration: a straight line at ``speed`` to ``goal`` (states and their velocities)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n = int(np.ceil(np.linalg.norm(goal - start) / (speed * dt))) + 1
    x = start + np.linspace(0.0, 1.0, n)[:, None] * (goal - start)
    u = np.vstack([np.diff(x, axis=0) / dt, np.zeros((1, 2))])
    return x, u


def test_a_task_without_demonstrations_teacher_or_held_out_runs_a_session(tmp_path, monkeypatch):
    """Only name, kind, dt, region, goal (and obstacles): a session from recorded files plans its queries."""
    path = tmp_path / "recorded.toml"
    path.write_text(RECORDED_ONLY)
    task = load_task(path)
    assert task.starts.shape == (0, 2) and "demonstrations" not in task.to_dict()
    assert task_from_dict(task.to_dict(), "again") == task
    files = []
    for i, start in enumerate([(-0.8, -0.5), (-0.8, 0.0), (-0.6, -0.8)]):
        files.append(tmp_path / f"d{i}.csv")
        files[-1].write_bytes(csv_bytes(*_straight_demo(start)))
    s = Session.create(tmp_path / "s", path, demos=files, settings=SessionSettings(n_queries=3, **FAST))
    drawn = []
    monkeypatch.setattr(figures, "query_figure", lambda learner, queries, p: drawn.append(queries))
    nq = s.next_queries(2, jobs=1)
    assert len(nq.queries) == 2 and all(task.region.contains(np.array([q]))[0] for q in nq.queries)
    assert np.array_equal(drawn[0], nq.queries)  # the picture shows the k queries printed, not the planner's 3


def test_the_query_picture_numbers_exactly_the_queries_given_and_draws_the_rollouts(tmp_path, simulated, monkeypatch):
    learner, _ = simulated
    saved = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, path: saved.append(fig) or Path(path))
    queries = np.array([[-0.7, 0.0], [-0.6, -0.6], [0.5, 0.8]])
    figures.query_figure(learner, queries, tmp_path / "q.png")
    ax = saved[0].axes[0]
    markers = [line for line in ax.lines if line.get_gid() == "query"]
    assert [tuple(m.get_xydata()[0]) for m in markers] == [tuple(q) for q in queries]
    assert [t.get_text() for t in ax.texts if t.get_text().isdigit()] == ["1", "2", "3"]
    paths, _ = figures.predicted_rollouts(learner, queries)
    drawn = {line.get_xydata().shape for line in ax.lines}
    assert all(p.shape in drawn for p in paths)  # one rollout from each query (and from each demonstration's start)


def test_a_simulated_run_of_a_task_without_starts_names_what_is_missing(tmp_path):
    path = tmp_path / "recorded.toml"
    path.write_text(RECORDED_ONLY)
    message = ("task 'recorded' has no [demonstrations] starts: a simulated run needs them "
               "(a session takes recorded demonstrations instead)")
    with pytest.raises(TaskError) as e:
        ActiveLearner(Point2DWorld(load_task(path)), **FAST)
    assert str(e.value) == message

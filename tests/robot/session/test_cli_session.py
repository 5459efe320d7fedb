"""The command line as a new user meets it: subprocess runs, bad input, Ctrl-C, and fuzzing (hypothesis).

Every outcome must be a success or a clean error: a non-zero exit, a message, and no traceback.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import run_queries
from robot.errors import TaskError
from planner.strategies import DEFAULT_STRATEGY
from robot.tasks import load_task

ROOT = Path(__file__).resolve().parents[3]
ENV = os.environ | {"PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
#: fuzzing outcomes by kind (printed at the end of the module: ``pytest -s``)
OUTCOMES: collections.Counter = collections.Counter()


def cli(*args, cwd=None, timeout=120):
    return subprocess.run([sys.executable, str(ROOT / "run_queries.py"), *map(str, args)], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=timeout)


def assert_clean_error(proc, message):
    assert proc.returncode != 0, proc.stdout
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    assert message in proc.stderr, proc.stderr


@pytest.mark.parametrize("args, message", [
    (["--n-components", "0"], "--n-components must be in [1, 200], got 0"),
    (["--q-components", "100000"], "--q-components must be in [1, 64], got 100000"),
    (["--seed", "-1"], "--seed must be in [0, 4294967295], got -1"),
    (["--beta", "nan"], "--beta must be finite"),
    (["--beta", "0"], "--beta must be in (0, 1e+06]"),
    (["--iterations", "100000000"], "--iterations must be in [0, 10000]"),
    (["--task", str(ROOT / "robot")], "is a directory, not a TOML file"),
])
def test_bad_flags_are_clean_errors_and_create_nothing(tmp_path, args, message):
    proc = cli(*args, "--out", tmp_path / "o", "--no-progress", cwd=tmp_path)
    assert_clean_error(proc, message)
    assert not (tmp_path / "o").exists() and not (tmp_path / "runs").exists()


def test_the_console_entry_point_exits_with_argparses_codes():
    """``--help`` and a usage error keep their exit codes through the supervising parent (0 and 2)."""
    proc = cli("--help")
    assert proc.returncode == 0 and "model settings" in proc.stdout
    proc = cli("--no-such-flag")
    assert proc.returncode == 2 and "usage:" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_output_folders_and_task_files(tmp_path):
    (tmp_path / "file").write_text("x")
    assert_clean_error(cli("--out", tmp_path / "file", cwd=tmp_path), "is a file, not a folder")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.geteuid() != 0:  # root writes anywhere
        assert_clean_error(cli("--out", locked / "o", cwd=tmp_path), "cannot create the output folder")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    assert_clean_error(cli("--task", bad, cwd=tmp_path), "latin1.toml: not UTF-8 text")
    text = (ROOT / "robot/tasks/reach2d.toml").read_text()
    escape = tmp_path / "escape.toml"
    escape.write_text(text.replace('name = "reach2d"', 'name = "../../outside"'))
    assert_clean_error(cli("--task", escape, cwd=tmp_path), "must be a plain name")
    assert not (tmp_path.parent / "outside").exists()


@pytest.mark.parametrize("edit, message", [
    (("starts = [[-0.9, 0.8], [-0.9, -0.8]]", "starts = []"), "demonstrations.starts is empty"),
    (("[query]", "[query]"), None),
    (("speed = 0.5", "speed = 1e-9"), "more than teacher.max_time"),
    (("dt = 0.05", "dt = 1e-9"), "steps, more than the limit"),
])
def test_load_time_problems_of_a_task(tmp_path, edit, message):
    if message is None:  # a query margin leaving no free space
        text = (ROOT / "robot/tasks/reach2d.toml").read_text() + "\n[query]\nmargin = 5.0\n"
        message = "query.margin = 5.0 leaves no free space"
    else:
        text = (ROOT / "robot/tasks/reach2d.toml").read_text().replace(*edit)
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(TaskError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_task(path)


def test_a_start_with_no_path_to_the_goal_is_refused_at_load(tmp_path):
    text = (ROOT / "robot/tasks/reach2d.toml").read_text() + (
        "\n[[obstacles]]\ncenter = [0.8, 0.0]\nhalf_size = [0.3, 0.02]\n"
        "[[obstacles]]\ncenter = [0.8, 0.3]\nhalf_size = [0.02, 0.01]\n")
    # a goal boxed in: walls on all four sides of it
    text = (ROOT / "robot/tasks/reach2d.toml").read_text() + "".join(
        f"\n[[obstacles]]\ncenter = {c}\nhalf_size = {h}\n" for c, h in
        [([0.8, 0.3], [0.3, 0.02]), ([0.8, -0.3], [0.3, 0.02]), ([0.48, 0.0], [0.02, 0.35]), ([0.98, 0.0], [0.02, 0.35])])
    path = tmp_path / "boxed.toml"
    path.write_text(text)
    with pytest.raises(TaskError, match="no path to the goal"):
        load_task(path)


@pytest.mark.slow
def test_teaching_workflow_on_the_command_line(tmp_path):
    """create -> next -> add -> status -> export, each printing what the README shows; bad input is clean."""
    from planner.loop import ActiveLearner
    from robot.point2d.world import Point2DWorld
    from robot.session.demo_bytes import csv_bytes, npz_bytes

    learner = ActiveLearner(Point2DWorld(load_task("reach2d")), seed=0, n_components=8, q_components=3)
    demos = tmp_path / "demos"
    demos.mkdir()
    d0, d1 = learner.demonstrations
    (demos / "0.csv").write_bytes(csv_bytes(d0.states, d0.actions))
    (demos / "1.npz").write_bytes(npz_bytes(d1.states, d1.actions))
    s = tmp_path / "s"
    p = cli("session", "create", s, "--task", "reach2d", "--demos", demos, "--n-components", "8", "--q-components", "3")
    assert p.returncode == 0 and f"2 demonstrations, strategy {DEFAULT_STRATEGY}" in p.stdout, p.stderr
    p = cli("session", "next", s, "-k", "2", "--json", tmp_path / "q.json", "--no-figure", "--jobs", "1")
    assert p.returncode == 0 and "demonstrate next from" in p.stdout and "predicted success" in p.stdout, p.stderr
    q = json.loads((tmp_path / "q.json").read_text())
    assert len(q["queries"]) == 2
    demo = learner.world.demonstrate(q["queries"][0])
    (tmp_path / "new.csv").write_bytes(csv_bytes(demo.states, demo.actions))
    p = cli("session", "add", s, tmp_path / "new.csv")
    assert p.returncode == 0 and "3 demonstrations" in p.stdout and "refit:" in p.stdout, p.stderr
    assert_clean_error(cli("session", "add", s, tmp_path / "new.csv"), "the same demonstration as demos/002.npz")
    p = cli("session", "status", s)
    assert p.returncode == 0 and "rounds 1, demonstrations 3" in p.stdout
    p = cli("session", "export", s)
    assert p.returncode == 0 and (s / "policy.json").is_file()
    assert_clean_error(cli("session", "next", tmp_path / "nothing"), "no such session folder")
    assert_clean_error(cli("session", "create", s, "--task", "reach2d", "--demos", demos), "already holds files")
    (tmp_path / "bad.csv").write_text("x0,x1,u0,u1\n0,0,1,0\n9,9,1,0\n")
    assert_clean_error(cli("session", "add", s, tmp_path / "bad.csv"), "bad.csv: row 1 (line 3): state [9.0, 9.0]")
    # --demos: the flat run plans from recorded files
    p = cli("--demos", demos, "--out", tmp_path / "flat", "--no-figures", "--n-components", "8", "--q-components", "3",
            "--jobs", "1")
    assert p.returncode == 0 and "demonstrate next from" in p.stdout, p.stderr
    assert (tmp_path / "flat" / "manifest.json").is_file()


def test_resume_continues_a_simulated_run_and_refuses_changed_settings(tmp_path):
    out = tmp_path / "run"
    common = ("--no-figures", "--no-progress", "--jobs", "1")
    p = cli("--task", "reach2d", "--strategy", "random", "--iterations", "1", "--n-components", "8",
            "--out", out, *common)
    assert p.returncode == 0, p.stderr
    rounds = lambda: len(json.loads((out / "history.json").read_text()))  # noqa: E731
    assert rounds() == 2  # round 0 (the initial fit) and round 1
    for flag, value, saved in (("--strategy", "paper", "'random'"), ("--n-components", "9", "8"),
                               ("--task", "reach2d_maze", "'reach2d'")):
        proc = cli("--resume", out, "--iterations", "2", flag, value, *common)
        assert_clean_error(proc, f"{flag} {value} differs from the run's {saved}")
    assert rounds() == 2  # nothing written by the refused resumes
    p = cli("--resume", out, "--iterations", "2", "--strategy", "random", *common)  # the saved value: accepted
    assert p.returncode == 0, p.stderr
    assert rounds() == 3
    assert_clean_error(cli("--resume", tmp_path / "nothing", "--iterations", "2", *common),
                       "not a run folder of run_queries.py")


def test_ctrl_c_stops_with_a_message_and_exit_130(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, str(ROOT / "run_queries.py"), "--iterations", "50", "--out", str(out),
                             "--no-progress", "--no-figures", "--n-components", "8", "--q-components", "3"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True)
    deadline = time.time() + 90
    while time.time() < deadline and run_queries.rounds_done(out) < 1:
        time.sleep(0.2)
    assert run_queries.rounds_done(out) >= 1
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 5  # promptly
    assert proc.returncode == 130
    assert "Traceback" not in err
    n = run_queries.rounds_done(out)
    assert f"interrupted after {n} rounds; results in {out}" in err
    from robot.session import Session

    s = Session.load(out / "sessions" / f"{DEFAULT_STRATEGY}-seed0")
    assert len(s.manifest["rounds"]) == n


# ----------------------------------------------------------------------------- fuzzing


TASK_TEXT = {name: (ROOT / f"robot/tasks/{name}.toml").read_text() for name in ("reach2d", "reach2d_corridor")}
VALUES = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                   st.text(max_size=8), st.lists(st.floats(-3, 3), max_size=3), st.just([]), st.just({}))


def _paths(table, prefix=()):
    for k, v in table.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _dump(table) -> str:
    """A minimal TOML writer (inline tables), enough for the mutated task files."""
    return "\n".join(f"{k} = {_toml_value(v)}" for k, v in table.items()) + "\n"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(TASK_TEXT)), data=st.data())
def test_fuzz_task_files_load_or_fail_cleanly(tmp_path, name, data):
    """Random mutations of a valid task file (a value replaced, a key dropped or added, bytes garbled)."""
    table = tomllib.loads(TASK_TEXT[name])
    kind = data.draw(st.sampled_from(["replace", "drop", "add", "garble"]))
    path = tmp_path / "fuzz.toml"
    if kind == "garble":
        raw = bytearray(TASK_TEXT[name].encode())
        for _ in range(data.draw(st.integers(1, 5))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        path.write_bytes(bytes(raw))
    else:
        keys = list(_paths(table))
        key = data.draw(st.sampled_from(keys))
        parent = table
        for k in key[:-1]:
            parent = parent[k]
        if kind == "replace":
            parent[key[-1]] = data.draw(VALUES)
        elif kind == "drop":
            del parent[key[-1]]
        else:
            parent[data.draw(st.text("abcxyz_", min_size=1, max_size=6))] = data.draw(VALUES)
        path.write_text(_dump(table))
    try:
        load_task(path)
        OUTCOMES["task: loaded"] += 1
    except TaskError as exc:
        assert str(exc)
        OUTCOMES[f"task: TaskError ({kind})"] += 1


FLAGS = {
    "--n-components": st.one_of(st.integers(-5, 300), st.just("x")),
    "--q-components": st.one_of(st.integers(-5, 10**6), st.just("1.5")),
    "--n-queries": st.integers(-2, 200),
    "--seed": st.one_of(st.integers(-10, 2**33), st.just("seed")),
    "--beta": st.sampled_from(["nan", "inf", "-1", "0", "1e7", "1", "0.5", "abc"]),
    "--stop-at": st.sampled_from(["0", "1", "1.5", "nan", "0.9"]),
    "--prune-dof": st.sampled_from(["-1", "0", "nan", "2"]),
    "--iterations": st.integers(-3, 20_000),
    "--batch": st.integers(-1, 500),
    "--repeats": st.integers(-1, 5000),
    "--jobs": st.integers(-1, 1000),
    "--strategy": st.sampled_from(["bogus", ",", "both", "paper", "random,coverage", "active"]),
    "--task": st.sampled_from(["reach2d", "panda/..", "../x", "no_such", "reach2d_corridor", "/"]),
}


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flags=st.dictionaries(st.sampled_from(sorted(FLAGS)), st.just(None), max_size=5), data=st.data())
def test_fuzz_flag_combinations_fail_cleanly_before_any_work(tmp_path, monkeypatch, capsys, flags, data):
    """Random flag combinations: argparse's usage error, a clean ``run-queries: error``, or (all valid) a run.

    A run whose flags are all valid is replaced by a stub (counted as "accepted"): the real runs
    are the subprocess tests above; what is fuzzed is that nothing invalid reaches them.
    """
    argv = []
    for flag in flags:
        argv += [flag, str(data.draw(FLAGS[flag]))]
    out = tmp_path / f"o{len(OUTCOMES)}-{time.monotonic_ns()}"
    monkeypatch.setattr(run_queries, "_simulate", lambda *a, **k: 0)
    t0 = time.perf_counter()
    try:
        code = run_queries.main(argv + ["--out", str(out), "--no-progress"])
    except SystemExit as exc:  # argparse: a value of the wrong type
        assert exc.code == 2
        assert "usage:" in capsys.readouterr().err
        OUTCOMES["flags: usage error"] += 1
        return
    err = capsys.readouterr().err
    assert time.perf_counter() - t0 < 60
    if code == 0:
        OUTCOMES["flags: accepted"] += 1
    else:
        assert code == 2 and err.startswith("run-queries: error: ") and "Traceback" not in err
        assert not out.exists()
        OUTCOMES["flags: clean error"] += 1


def test_fuzz_report():
    """Print the fuzzing counts (cases tried, outcomes by kind)."""
    print("\nfuzzing outcomes:", dict(sorted(OUTCOMES.items())), "total", sum(OUTCOMES.values()))

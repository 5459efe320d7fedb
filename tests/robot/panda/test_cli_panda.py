"""A one-round active-learning loop on the Panda task, through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import run_queries
from robot.panda.world import PandaWorld
from robot.tasks import load_task


TASK_FILE = Path(run_queries.__file__).resolve().parent / "robot" / "tasks" / "panda_box.toml"


@pytest.mark.slow
@pytest.mark.parametrize("space", ["task", "joint"])
def test_one_round_panda_loop_writes_history_and_pictures(tmp_path, space):
    out = tmp_path / "panda"
    task_file = tmp_path / "panda_box.toml"
    text = TASK_FILE.read_text()
    assert 'space = "task"' in text
    task_file.write_text(text.replace('space = "task"', f'space = "{space}"'))
    assert run_queries.main(["--task", str(task_file), "--iterations", "1", "--out", str(out), "--no-progress"]) == 0
    history = json.loads((out / "history.json").read_text())
    assert [r["iteration"] for r in history] == [0, 1]
    assert [r["n_demos"] for r in history] == [11, 12]
    for r in history:
        assert {"query", "q_entropy", "marginal_entropy", "success_rate", "seconds"} <= set(r)
        # the default strategy does not read the query planner: no round builds or runs it
        assert 0.0 <= r["success_rate"] <= 1.0 and r["q_entropy"] is None
    # the demonstrated query is an admissible start, by the world's exact checks
    world = PandaWorld(load_task(task_file))
    q = np.array(history[0]["query"])
    assert world.feasibility_margin(q) >= 0
    for name in ("panda_initial_starts.png", "panda_queries.png", "entropy.png"):
        assert (out / name).stat().st_size > 10_000


def test_ctrl_c_inside_the_first_panda_round_stops_promptly(tmp_path):
    """Ctrl-C while the first round still runs (teacher demonstrations, the NLP build, IPOPT): exit 130
    within seconds, the message, no traceback, and the run folder left loadable (no round written)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = Path(run_queries.__file__).resolve().parent
    out = tmp_path / "o"
    env = os.environ | {"PYTHONPATH": str(root), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(root / "run_queries.py"), "--task", "panda_box", "--iterations", "3",
                             "--out", str(out), "--no-progress", "--no-figures", "--jobs", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not out.is_dir():
        time.sleep(0.2)
    time.sleep(4.0)  # well inside round 0: the 11 teacher demonstrations alone take ~20 s
    assert proc.poll() is None and run_queries.rounds_done(out) == 0
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.time() - t0 < 5, err
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert f"interrupted after 0 rounds; results in {out}" in err

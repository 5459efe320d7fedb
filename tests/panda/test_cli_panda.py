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
        assert 0.0 <= r["success_rate"] <= 1.0 and np.isfinite(r["q_entropy"])
    # the demonstrated query is an admissible start, by the world's exact checks
    world = PandaWorld(load_task(task_file))
    q = np.array(history[0]["query"])
    assert world.feasibility_margin(q) >= 0
    for name in ("panda_initial_starts.png", "panda_queries.png", "entropy.png"):
        assert (out / name).stat().st_size > 10_000

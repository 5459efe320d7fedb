"""``bench/refit_replay.py`` refits a recorded run's data by the run's rule and with the warm start."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import learning_curves as lc  # noqa: E402
import refit_replay  # noqa: E402


def test_the_replay_repeats_the_run_s_own_refits_and_adds_the_warm_rule(tmp_path):
    job = dict(layout="reach2d", strategy="visits", seed=0, rounds=1, held_out=20, batch=1, evaluator="model",
               oracle_candidates=3, monitor_q=False)
    rows = lc.run_one(job)
    log = tmp_path / "run.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "replay.jsonl"
    # the 2D world's own held-out starts are not the bench's: compare the monitors, which are the same starts
    assert refit_replay.main([str(log), "--strategy", "visits", "--seed", "0", "--out", str(out)]) == 0
    replay = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["round"] for r in replay] == [1]
    for r, run in zip(replay, rows[1:]):
        assert r["fresh_monitor"] == run["predicted_success"]  # the run's own refit, repeated exactly
        assert r["warm_monitor"] >= r["fresh_monitor"]  # the warm rule keeps the fresh fit unless better
        assert isinstance(r["warm_kept"], bool) and 0.0 <= r["warm_success"] <= 1.0
    with pytest.raises(SystemExit):
        refit_replay.main([str(log), "--strategy", "random", "--seed", "0", "--out", str(out)])


def test_a_missing_run_file_is_refused_by_name(tmp_path, capsys):
    with pytest.raises(SystemExit):
        refit_replay.main([str(tmp_path / "none.jsonl"), "--strategy", "visits", "--seed", "0",
                           "--out", str(tmp_path / "o.jsonl")])
    assert "no such file" in capsys.readouterr().err and not (tmp_path / "o.jsonl").exists()

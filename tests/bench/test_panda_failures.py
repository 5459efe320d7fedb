"""``bench/panda_failures.py --replay`` refuses a missing log, a run it does not hold or added random
demonstrations, by name, before any work."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import panda_failures  # noqa: E402


def test_a_missing_log_or_run_is_refused_by_name(tmp_path, capsys):
    with pytest.raises(SystemExit):
        panda_failures.main(["--task", "panda_wide", "--replay", str(tmp_path / "none.jsonl")])
    assert "no such file" in capsys.readouterr().err
    log = tmp_path / "run.jsonl"
    log.write_text(json.dumps({"layout": "panda_wide", "strategy": "random", "seed": 0, "round": 0,
                               "queries": [[0.0] * 7], "success": 0.5}) + "\n")
    with pytest.raises(SystemExit):
        panda_failures.main(["--task", "panda_wide", "--replay", str(log), "--strategy", "visits"])
    assert "no run of 'visits' with seed 0 on panda_wide" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        panda_failures.main(["--task", "panda_wide", "--replay", str(log), "--strategy", "random", "--random-demos", "3"])
    assert "--random-demos and --replay" in capsys.readouterr().err

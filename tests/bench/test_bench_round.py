"""``bench/bench_round.py`` runs its settings on one learner and compares their queries."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_round", ROOT / "bench" / "bench_round.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_round_bench_prints_every_stage_and_the_same_queries(capsys):
    bench = _bench()
    assert bench.main(["--layout", "reach2d", "--strategy", "visits", "--rounds", "2",
                       "--settings", "jobs=1", "jobs=2"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| jobs")]
    assert len(rows) == 2
    assert all(line.rstrip().endswith("| yes |") for line in rows), out  # same queries in both settings
    assert "monitor s | strategy s | teacher s | refit s" in out


def test_round_bench_refuses_unknown_settings():
    with pytest.raises(SystemExit, match="unknown setting"):
        _bench().parse_setting("cores=2")
    assert _bench().parse_setting("jobs=2;fit_seeds=3") == {"jobs": 2, "stabilizer": None, "fit_seeds": 3,
                                                            "fit_warm": None}
    assert _bench().parse_setting("fit_warm=False")["fit_warm"] is False
    for bad in ("fit_seeds=0", "fit_seeds=three", "jobs=-1"):
        with pytest.raises(SystemExit, match="integer >= 1"):
            _bench().parse_setting(bad)
    with pytest.raises(SystemExit, match="true or false"):
        _bench().parse_setting("fit_warm=1")

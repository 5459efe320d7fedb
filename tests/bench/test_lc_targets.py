"""The learning curves' target measures against a direct computation on made-up rows."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import lc_targets  # noqa: E402


def _rows(strategy, success, **extra):
    return [{"layout": "L", "strategy": strategy, "seed": s, "round": j, "n_demos": 2 + j, "success": v,
             "held_out_sha": f"h{s}", "initial_sha": f"i{s}", **extra}
            for s, curve in enumerate(success) for j, v in enumerate(curve)]


def test_the_measures_are_those_of_a_direct_computation(tmp_path, capsys):
    rng = np.random.default_rng(0)
    A = rng.uniform(0, 1, size=(4, 6))
    B = rng.uniform(0, 1, size=(4, 6))
    A[2, 5] = A[2, 0] - 0.1  # seed 2 ends below its start
    rows = _rows("visits", A.tolist()) + _rows("random", B.tolist())
    m = lc_targets.measures(rows, "L", "visits", first=2)
    d = (A - B)[:, 2:].mean(axis=1)
    assert m["margin"] == pytest.approx((d.mean(), d.std(ddof=1) / 2))
    per = [((A - B)[:, j].mean(), (A - B)[:, j].std(ddof=1) / 2) for j in range(6)]
    assert m["behind_2se"] == [j for j, (mu, se) in enumerate(per) if mu < -2 * se]
    assert m["behind_1se"] == [j for j, (mu, se) in enumerate(per) if mu < -se]
    assert m["final"][:2] == pytest.approx((A[:, 5].mean(), A[:, 5].std(ddof=1) / 2)) and m["final"][2] == 7
    assert m["swing"][0] == pytest.approx(np.abs(np.diff(A.mean(axis=0))).mean())
    assert m["worst_drop"] == pytest.approx(max(0.0, max(A[i, j] - A[i, j + 1] for i in range(4) for j in range(5))))
    assert 2 in m["below_start"] and m["below_start"] == [i for i in range(4) if A[i, 5] < A[i, 0]]
    # one strategy under two settings, through the command line
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in _rows("visits", A.tolist(), fit_warm=True)
                            + _rows("visits", B.tolist())))
    assert lc_targets.main([str(path), "--layout", "L", "--strategy", "visits", "--against", "visits", "--first", "2",
                            "--where", "fit_warm=true", "--against-where", "fit_warm=false"]) == 0
    assert f"paired margin: {d.mean():+.3f}" in capsys.readouterr().out


def test_rows_that_are_not_paired_or_do_not_overlap_are_refused():
    a = _rows("visits", [[0.5, 0.6]])
    with pytest.raises(ValueError, match="different held_out_sha"):
        lc_targets.measures(a + [r | {"held_out_sha": "other"} for r in _rows("random", [[0.5, 0.5]])], "L", "visits")
    with pytest.raises(ValueError, match="no seed with rounds"):
        lc_targets.measures(a, "L", "visits")


def test_bad_filters_and_missing_files_are_refused_by_name(tmp_path, capsys):
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in _rows("visits", [[0.5, 0.6]]) + _rows("random", [[0.5, 0.5]])))
    for argv, message in (([str(path), "--where", "fit_warm"], "'fit_warm' is not FIELD=VALUE"),
                          ([str(path), "--against-where", "=1"], "'=1' is not FIELD=VALUE"),
                          ([str(tmp_path / "none.jsonl")], "no such file")):
        with pytest.raises(SystemExit):
            lc_targets.main(argv + ["--layout", "L", "--strategy", "visits"])
        assert message in capsys.readouterr().err


def test_the_held_out_shipper_refuses_a_task_that_is_not_a_panda_task(capsys):
    import panda_held_out

    with pytest.raises(SystemExit):
        panda_held_out.main(["reach2d"])
    assert "reach2d: not a Panda task" in capsys.readouterr().err

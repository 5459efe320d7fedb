"""The learning-curve benchmark: paired seeds, determinism, and a reduced run (the CI form of the experiment)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import learning_curves as lc  # noqa: E402


def _job(tmp_path, strategy, seed, rounds=2):
    return dict(layout="reach2d", strategy=strategy, seed=seed, rounds=rounds, held_out=20, batch=1,
                evaluator="model", oracle_candidates=3, monitor_q=False, log=str(tmp_path / "log.jsonl"))


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def test_reduced_run_is_paired_and_summarised(tmp_path, capsys):
    # 2 seeds x 2 rounds x 2 strategies through the script's own entry point, in 2 processes
    out = tmp_path / "lc"
    assert lc.main(["--layouts", "reach2d", "--strategies", "visits,random", "--seeds", "2", "--rounds", "2",
                    "--held-out", "20", "--jobs", "2", "--out", str(out)]) == 0
    data = json.loads(out.with_suffix(".json").read_text())
    rows = data["rows"]
    assert len(rows) == 2 * 2 * 3
    logged = [json.loads(line) for line in out.with_suffix(".jsonl").read_text().splitlines()]
    assert len(logged) == len(rows)  # every round was written as it finished
    for seed in (0, 1):
        mine = [r for r in rows if r["seed"] == seed]
        # the pairing: same held-out starts and initial demonstrations for every strategy ...
        assert len({r["held_out_sha"] for r in mine}) == 1 and len({r["initial_sha"] for r in mine}) == 1
        # ... and the same BGMM seed: round 0 (same data) gives the same held-out success
        assert len({r["success"] for r in mine if r["round"] == 0}) == 1
    assert out.with_suffix(".png").stat().st_size > 5_000
    text = capsys.readouterr().out
    assert "visits − random" in text and "demonstrations to reach 80 % / 90 %" in text
    summ = data["summary"]["reach2d"]
    d = summ["paired_to_random"]["visits"]
    assert d[0] == [0.0, 0.0] and len(d) == 3
    assert data["machine"]["packages"]["casadi"] and data["code"] and data["command"].endswith("--out " + str(out))
    # rows that are not paired (another run's held-out starts under the same seed) are refused by name
    other = [r | {"held_out_sha": "0" * 16} if r["strategy"] == "random" else r for r in rows]
    with pytest.raises(ValueError, match="reach2d seed 0: the rows of 'visits' and 'random' have different held_out_sha"):
        lc.summarise(other)


def test_same_seed_gives_the_same_curve(tmp_path):
    a = lc.run_one(_job(tmp_path, "coverage", 3))
    b = lc.run_one(_job(tmp_path, "coverage", 3))
    assert _strip(a) == _strip(b)
    assert [r["n_demos"] for r in a] == [2, 3, 4]


def test_warm_fits_are_a_run_of_their_own_and_the_rows_say_so(tmp_path):
    plain = lc.run_one(_job(tmp_path, "random", 0, rounds=1))
    warm = lc.run_one(_job(tmp_path, "random", 0, rounds=1) | {"fit_warm": True})
    assert all(r["fit_warm"] is True for r in warm) and not any("fit_warm" in r for r in plain)
    assert lc._run_key(plain[0]) != lc._run_key(warm[0])
    assert lc._run_key(plain[0]) == lc._run_key(plain[0] | {"fit_warm": False})  # rows before the option
    assert warm[0]["success"] == plain[0]["success"]  # round 0: nothing to warm-start from


def test_oracle_reference_uses_validation_starts_disjoint_from_the_held_out_ones(tmp_path):
    from robot.tasks import load_task

    task = load_task("reach2d")
    held = lc.held_out(task, 20, lc.HELD_OUT_SEED)
    val = lc.held_out(task, 10, lc.VALIDATION_SEED)
    assert not (np.abs(held[:, None] - val[None]).sum(-1) < 1e-12).any()
    rows = lc.run_one(_job(tmp_path, "oracle", 0, rounds=1))
    assert rows[1]["n_demos"] == 3 and len(rows[0]["queries"]) == 1


def test_paired_difference_and_reach():
    a = ([0, 1, 2], np.array([[0.5, 0.9], [0.4, 0.8], [0.6, 1.0]]))
    b = ([0, 1, 2], np.array([[0.5, 0.7], [0.4, 0.7], [0.6, 0.7]]))
    mean, se = lc.paired(a, b, 1)
    assert mean == pytest.approx(0.2) and se == pytest.approx(np.std([0.2, 0.1, 0.3], ddof=1) / np.sqrt(3))
    assert lc.first_reaching(np.array([0.2, 0.85, 0.95]), np.array([2, 3, 4]), 0.9) == 4
    assert lc.first_reaching(np.array([0.2, 0.5]), np.array([2, 3]), 0.9) == np.inf
    assert lc.parse_spec("coverage@radius=0.2;n_candidates=50") == ("coverage", {"radius": 0.2, "n_candidates": 50})


@pytest.mark.parametrize("flags", [["--first-seed", "-1"], ["--seeds", "0"], ["--fit-seeds", "0"]])
def test_bad_seed_ranges_are_refused_before_anything_runs(tmp_path, capsys, flags):
    out = tmp_path / "lc"
    with pytest.raises(SystemExit) as exc:
        lc.main(["--layouts", "reach2d", "--strategies", "random", "--rounds", "0", "--out", str(out), *flags])
    assert exc.value.code == 2
    assert "--first-seed" in capsys.readouterr().err
    assert not out.with_suffix(".jsonl").exists()


def test_first_seed_runs_the_same_seeds_a_whole_run_would(tmp_path):
    """``--first-seed 1 --seeds 1`` runs seed 1 alone, row for row what seed 1 of a whole run gives."""
    out = tmp_path / "split"
    assert lc.main(["--layouts", "reach2d", "--strategies", "random", "--first-seed", "1", "--seeds", "1",
                    "--rounds", "1", "--held-out", "20", "--jobs", "1", "--out", str(out)]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert {r["seed"] for r in rows} == {1}
    alone = lc.run_one(_job(tmp_path, "random", 1, rounds=1) | {"stabilizer": None, "n_components": None})
    assert _strip(rows) == _strip(alone)


def test_a_mismatched_world_is_judged_by_its_own_dynamics(tmp_path):
    """--mismatch: the teacher and the evaluator live in the mismatched world; the rows say so."""
    job = _job(tmp_path, "random", 0, rounds=1)
    nominal = lc.run_one(job)
    wrong = lc.run_one(job | {"mismatch": {"servo_rate": 5.0, "actuator_gain": 0.5}})
    assert all(r["mismatch"] == {"servo_rate": 5.0, "actuator_gain": 0.5} for r in wrong)
    assert "mismatch" not in nominal[0]
    assert lc._run_key(nominal[0]) != lc._run_key(wrong[0])
    assert [r["success"] for r in wrong] != [r["success"] for r in nominal]  # a slower, weaker world


def test_bad_mismatch_specs_are_refused(capsys):
    for spec in ("servo_rate", "servo_rate=fast", "mass=2", "actuator_gain=-1", "actuation_noise=2"):
        with pytest.raises(SystemExit):
            lc.main(["--mismatch", spec, "--out", "/nonexistent/x"])
        assert "--mismatch" in capsys.readouterr().err


def test_the_splits_draw_disjoint_held_out_starts_and_old_rows_are_dev(tmp_path):
    from robot.tasks import load_task

    task = load_task("reach2d")
    dev, test = (lc.held_out(task, 50, lc.SPLITS[s]) for s in ("dev", "test"))
    val = lc.held_out(task, 25, lc.VALIDATION_SEED)
    assert lc.SPLITS["dev"] == lc.HELD_OUT_SEED  # the rows written before the split are dev rows
    for a, b in ((dev, test), (test, val)):
        assert not (np.abs(a[:, None] - b[None]).sum(-1) < 1e-12).any()
    old = {"layout": "reach2d", "strategy": "random", "seed": 0, "evaluator": "model", "round": 0, "success": 0.5,
           "n_demos": 2}
    assert lc._run_key(old) == lc._run_key(old | {"split": "dev"}) != lc._run_key(old | {"split": "test"})
    log = tmp_path / "log.jsonl"  # --resume keeps a run only of the same split
    log.write_text("\n".join(json.dumps(old | {"round": i}) for i in (0, 1)) + "\n")
    done = lc.completed_runs(log, 1)
    assert lc._run_key(old | {"split": "dev"}) in done and lc._run_key(old | {"split": "test"}) not in done
    summary = lc.summarise([old, old | {"split": "test"}], file=open(tmp_path / "s.txt", "w"))
    assert set(summary) == {"reach2d [dev]", "reach2d [test]"}
    assert set(lc.summarise([old], file=open(tmp_path / "t.txt", "w"))) == {"reach2d"}


def test_the_panda_test_split_is_another_draw_of_the_task_s_own_held_out_rule():
    from robot.tasks import load_task

    dev = load_task("panda_wide").held_out_seed
    test = lc.panda_test_seed(dev)
    assert test == lc.panda_test_seed(dev) and test != dev  # deterministic, not the dev draws
    assert len({lc.panda_test_seed(s) for s in range(50)}) == 50  # a task's own seed keeps its test seed apart


def test_generated_layouts_are_named_by_their_seed():
    assert lc.expand_layouts("reach2d,gen:0-2,gen7,gen:4") == ["reach2d", "gen0", "gen1", "gen2", "gen7", "gen4"]
    assert [lc.generated_seed(n) for n in ("gen3", "gen03", "generic", "reach2d")] == [3, None, None, None]
    with pytest.raises(SystemExit):
        lc.main(["--layouts", "gen:2-1", "--strategies", "random", "--out", "/nonexistent/x"])


def test_a_noisy_world_changes_the_curve_and_the_rows_say_so(tmp_path):
    job = _job(tmp_path, "random", 0, rounds=1)
    nominal = lc.run_one(job)
    noisy = lc.run_one(job | {"mismatch": {"actuation_noise": 0.5}})
    assert all(r["mismatch"] == {"actuation_noise": 0.5} and r["split"] == "dev" for r in noisy)
    assert [r["success"] for r in noisy] != [r["success"] for r in nominal]


def test_a_runs_refit_settings_are_the_given_ones_else_those_of_the_world_it_builds():
    """``--resume`` matches a run by its refit settings, so a run records the kind's when none are given: the
    same ones the world has once built (a joint-space Panda policy keeps one fit and no warm candidate)."""
    from dataclasses import replace

    from robot.registry import make_world, task_defaults

    wide = lc.load_layout("panda_wide")
    for task in (wide, replace(wide, policy_space="joint"), lc.load_layout("reach2d")):
        world = make_world(task)
        assert task_defaults(task) == dict(world.defaults)
        got = lc.refit_settings(task, None, None)
        assert got == {"fit_seeds": world.defaults.get("fit_seeds", 1), "fit_warm": world.defaults.get("fit_warm", False)}
    assert lc.refit_settings(wide, 2, True) == {"fit_seeds": 2, "fit_warm": True}
    assert lc.refit_settings(replace(wide, policy_space="joint"), None, None) == {"fit_seeds": 1, "fit_warm": False}

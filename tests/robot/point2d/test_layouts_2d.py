"""Generated random 2D layouts: they load, pass their checks, depend on the seed alone, and run in the loop."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from models.errors import InvalidInputError
from robot.point2d.layouts import REASONS, LayoutRules, draw_layout, generate_layout, main, parse_seeds, write_layout
from robot.tasks import load_task

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "bench"))
import learning_curves as lc  # noqa: E402

#: Seeds whose layouts are drawn in few draws (the checks are the slow part).
SEEDS = (1, 2, 5)


@pytest.fixture(scope="module")
def layouts():
    return {seed: draw_layout(seed) for seed in SEEDS}


def test_layouts_load_from_their_files_and_pass_the_checks(layouts, tmp_path):
    rules = LayoutRules()
    for seed, layout in layouts.items():
        task = layout.task
        assert task.name == f"gen{seed}" and load_task(write_layout(layout, tmp_path)) == task
        assert set(layout.rejections) == set(REASONS) and layout.draw == sum(layout.rejections.values())
        assert rules.n_obstacles[0] <= len(task.obstacles) <= rules.n_obstacles[-1]
        margin = task.teacher.margin
        assert task.clearance(task.goal_position) >= margin and np.all(task.clearance(task.starts) >= margin)
        assert np.all(task.distance_to_goal(task.starts) > task.held_out.min_goal_distance)
        assert layout.teachable >= rules.min_teachable and layout.initial_success < rules.max_initial_success
    assert len({layout.task for layout in layouts.values()}) == len(SEEDS)


def test_the_layout_is_a_function_of_the_seed_and_the_region_units(layouts):
    assert generate_layout(5) == layouts[5].task
    # the rules are in the region's units: on a region 10x larger the same layout, scaled
    big = generate_layout(5, region=((-10.0, -10.0), (10.0, 10.0)))
    small = layouts[5].task.scaled(10.0)
    for a, b in zip(big.obstacles, small.obstacles):
        np.testing.assert_allclose(a.center + a.half_size, b.center + b.half_size, atol=1e-9)
    np.testing.assert_allclose(big.starts, small.starts, atol=1e-9)
    assert big.teacher.margin == pytest.approx(small.teacher.margin)


def test_two_rounds_of_the_loop_run_on_each_layout(layouts, tmp_path):
    for seed, layout in layouts.items():  # the defaults on one; the cheap baseline and tracker on the others
        default = seed == SEEDS[0]
        rows = lc.run_one(dict(layout=layout.task.name, task=layout.task.to_dict(), seed=0, rounds=2, held_out=20,
                               strategy="visits" if default else "random", stabilizer=None if default else "calibrated",
                               batch=1, evaluator="model", oracle_candidates=3, monitor_q=False, split="test"))
        assert [r["n_demos"] for r in rows] == [2, 3, 4] and all(r["split"] == "test" for r in rows)
        assert all(len(r["queries"]) == 1 for r in rows[:-1])


def test_bad_seeds_and_rules_are_refused(tmp_path, capsys):
    assert parse_seeds("0-2,7") == [0, 1, 2, 7]
    for bad in ("a", "3-1", "-1", ""):
        with pytest.raises(InvalidInputError, match="seeds"):
            parse_seeds(bad)
    with pytest.raises(InvalidInputError, match="seed must be an integer >= 0"):
        draw_layout(-1)
    with pytest.raises(InvalidInputError, match="half_size"):
        LayoutRules(half_size=(0.2, 0.1))
    with pytest.raises(SystemExit):
        main(["--seeds", "x", "--out", str(tmp_path)])
    assert "seeds" in capsys.readouterr().err

"""The recorded demonstrations' input checks: actions above the actuator limit, a path in another unit,
and the region tolerance as a fraction of the task's length unit; every message asserted."""

from __future__ import annotations

import re

import numpy as np
import pytest

from robot.errors import DemonstrationFileError
from robot.session.demo_files import DemonstrationReader
from robot.tasks import load_task


@pytest.fixture(scope="module")
def task():
    return load_task("reach2d")  # region [-1, 1]^2 (diagonal 2.828, length unit 1), max_speed 1


@pytest.fixture(scope="module")
def task_mm(task):
    return task.scaled(1000.0)  # the same task in millimetres: region [-1000, 1000]^2, max_speed 1000


def _line(a, b, n=11):
    return np.asarray(a, float) + np.linspace(0.0, 1.0, n)[:, None] * (np.asarray(b, float) - np.asarray(a, float))


# ----------------------------------------------------------------------------- actions above the limit


def test_an_action_above_the_speed_limit_is_refused_naming_the_largest_and_the_key(task, tmp_path):
    x = _line([-0.9, 0.0], [-0.5, 0.0], 4)
    u = np.array([[1.0, 0.0], [1.5, -0.2], [0.5, -2.5], [0.0, 0.0]])
    path = tmp_path / "fast.npz"
    np.savez(path, states=x, actions=u)
    with pytest.raises(DemonstrationFileError) as e:
        DemonstrationReader(task).read(path)
    assert str(e.value) == (
        f"{path}: row 1: action u0 = 1.5 exceeds the limit 1 of [rollout] max_speed; the largest |u_i| of the "
        f"file is 2.5, and a rollout would clip it silently: raise [rollout] max_speed in the task file if the "
        f"robot moves that fast, else record the demonstration more slowly")


def test_exactly_the_limit_passes_and_derived_actions_are_checked_too(task):
    x = _line([-0.9, 0.0], [-0.5, 0.0], 5)  # steps of 0.1
    u = np.tile([1.0, -1.0], (5, 1))
    assert DemonstrationReader(task).from_arrays(x, u).demonstration.actions.max() == 1.0
    DemonstrationReader(task).from_arrays(x, dt=0.1)  # finite differences: exactly 1
    with pytest.raises(DemonstrationFileError, match=re.escape(
            "<arrays>: row 0: action (finite difference of the states) u0 = 2 exceeds the limit 1 of "
            "[rollout] max_speed; the largest |u_i| of the file is 2")):
        DemonstrationReader(task).from_arrays(x, dt=0.05)


def test_the_speed_limit_is_in_the_tasks_units(task_mm):
    x = _line([-900.0, 0.0], [-500.0, 0.0], 5)  # 100 mm per 0.1 s = 1000 mm/s, the limit
    DemonstrationReader(task_mm).from_arrays(x, dt=0.1)
    with pytest.raises(DemonstrationFileError, match="u0 = 2000 exceeds the limit 1000 of"):
        DemonstrationReader(task_mm).from_arrays(x, dt=0.05)


# ----------------------------------------------------------------------------- a path in another unit


def test_a_path_in_metres_given_to_a_millimetre_task_is_refused(task_mm):
    x = _line([-0.9, 0.0], [0.8, 0.0], 40)  # metres: inside the region, near the origin
    with pytest.raises(DemonstrationFileError) as e:
        DemonstrationReader(task_mm).from_arrays(x, dt=0.05, source="m.csv")
    assert str(e.value) == (
        "m.csv: the path's extent 1.7 (diagonal of its bounding box) is below 1/100 x the region's 2828: the file "
        "looks like it is in a unit 1000x larger than the task's (its numbers 1000x too small, e.g. metres for a "
        "millimetre task)")


def test_a_path_in_millimetres_given_to_a_metre_task_is_refused(task):
    x = _line([-900.0, 0.0], [800.0, 0.0], 40)
    with pytest.raises(DemonstrationFileError) as e:
        DemonstrationReader(task).from_arrays(x, np.zeros((40, 2)), source="mm.csv")
    assert str(e.value) == (
        "mm.csv: the path's extent 1700 (diagonal of its bounding box) is above 100 x the region's 2.828: the file "
        "looks like it is in a unit 1000x smaller than the task's (its numbers 1000x too large, e.g. millimetres for "
        "a metre task)")


def test_the_extent_rule_bounds_are_the_class_constant(task):
    """Extents just inside [D / 100, D * 100] pass (D = 2 sqrt 2); a path that does not move is left to the other checks."""
    d = 2 * np.sqrt(2) / DemonstrationReader.EXTENT_RATIO
    x = np.array([[0.5, 0.5], [0.5 + 1.001 * d / np.sqrt(2), 0.5 + 1.001 * d / np.sqrt(2)]])
    DemonstrationReader(task).from_arrays(x, np.zeros((2, 2)))
    with pytest.raises(DemonstrationFileError, match="below 1/100 x the region's 2.828"):
        DemonstrationReader(task).from_arrays(0.5 + 0.998 * (x - 0.5), np.zeros((2, 2)))
    DemonstrationReader(task).from_arrays(np.full((3, 2), 0.5), np.zeros((3, 2)))


# ----------------------------------------------------------------------------- tolerance in length units


def test_the_tolerance_is_a_fraction_of_the_length_unit(task_mm):
    """0.02 of a 1000 mm length unit is 20 mm: a state 15 mm outside passes, 25 mm outside is refused."""
    assert task_mm.length_unit == 1000.0
    u = np.zeros((2, 2))
    reader = DemonstrationReader(task_mm, tolerance=0.02)
    assert reader.allowance == 20.0
    reader.from_arrays(np.array([[-900.0, 0.0], [-1015.0, 0.0]]), u)
    with pytest.raises(DemonstrationFileError, match=re.escape(
            "<arrays>: row 1: state [-1025.0, 0.0] is outside the region [[-1000.0, -1000.0], [1000.0, 1000.0]] "
            "by more than the tolerance 20 (0.02 x the task's length unit 1000)")):
        reader.from_arrays(np.array([[-900.0, 0.0], [-1025.0, 0.0]]), u)
    # inside an obstacle: the upper-left wall of reach2d, x in [-400, -200] mm, 25 mm deep
    with pytest.raises(DemonstrationFileError, match=re.escape(
            "row 1: state [-375.0, 400.0] is inside an obstacle (signed distance -25 < -20, the tolerance 20 "
            "(0.02 x the task's length unit 1000))")):
        reader.from_arrays(np.array([[-900.0, 400.0], [-375.0, 400.0]]), u)


def test_the_builtin_task_tolerance_is_unchanged(task):
    reader = DemonstrationReader(task, tolerance=0.02)
    assert reader.allowance == 0.02
    with pytest.raises(DemonstrationFileError, match=r"by more than the tolerance 0\.02$"):
        reader.from_arrays(np.array([[-0.9, 0.0], [-1.03, 0.0]]), np.zeros((2, 2)))

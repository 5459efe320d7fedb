"""The Panda cup-in-a-box task file: schema validation, feasibility of the starts and of the goal."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from robot.errors import TaskError
from robot.panda import HAND_FRAME, CollisionCallback, CollisionWorld, load_panda, solve_cup_ik, symbolic_fk, tilt
from robot.panda.feasibility import infeasibility
from robot.tasks.loader import task_from_dict
from robot.panda.geometry import SIDES
from robot.panda.task import PandaTask
from robot.panda.task_file import parse_task


@pytest.fixture(scope="module")
def raw() -> dict:
    text = (resources.files("robot.tasks") / "panda_box.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


@pytest.fixture(scope="module")
def world(task, panda):
    return CollisionWorld(panda, task)


def test_loader_builds_the_task(task):
    assert isinstance(task, PandaTask)
    assert task.name == "panda_box" and task.kind == "panda"
    assert task.state_dim == task.action_dim == 7
    assert task.starts.shape == (11, 7)
    panda = load_panda()
    np.testing.assert_array_equal(task.query_lower, panda.lower)  # default query region
    np.testing.assert_array_equal(task.query_upper, panda.upper)
    assert {w.name for w in task.box.walls()} == {SIDES[s] for s in SIDES if s not in task.box.open_sides}


def test_geometry_is_realistic(task):
    base_distance = np.linalg.norm(task.box.position[:2])
    assert 0.45 <= base_distance <= 0.7
    assert np.all((task.box.inner_size >= 0.2) & (task.box.inner_size <= 0.35))
    assert {"+z", "-z"}.isdisjoint(task.box.open_sides)  # closed at top and bottom
    table = next(o for o in task.obstacles if o.name == "table")
    assert table.position[2] + table.size[2] / 2 == pytest.approx(0.0)  # the robot stands on it


def test_all_starts_are_feasible_and_upright(task, world):
    panda = load_panda()
    margin = task.tolerances.collision_margin
    for i, q in enumerate(task.starts):
        assert np.all((panda.lower <= q) & (q <= panda.upper)), i
        assert tilt(task.cup_pose(q)[1]) <= task.tolerances.tilt, i
        assert world.is_collision_free(q, margin), (i, world.closest_pair(q))
        assert infeasibility(task, q, world) is None


def test_starts_are_in_front_of_open_sides(task):
    """Each start's cup is outside the cavity, beyond one open face and facing it."""
    half = task.box.inner_size / 2
    for i, q in enumerate(task.starts):
        local = task.box.to_local(task.cup_pose(q)[0])
        assert abs(local[2]) < half[2] + 0.1, i  # at the box's heights
        faces = []
        for side in task.box.open_sides:
            axis, sign = {"x": 0, "y": 1}[side[1]], (1.0 if side[0] == "+" else -1.0)
            other = 1 - axis
            if sign * local[axis] > half[axis] + task.cup.radius and abs(local[other]) <= half[other] + 0.02:
                faces.append(side)
        assert faces, (i, local)


def test_target_is_reachable_and_collision_free(task, world):
    q = task.target.configuration
    assert task.reached(q)
    assert world.is_collision_free(q, task.tolerances.collision_margin)
    local = task.box.to_local(task.target.position)
    assert np.all(np.abs(local) < task.box.inner_size / 2)


def test_target_ik_from_a_start(task, world):
    """Upright, collision-constrained IPOPT IK (symbolic FK + collision callback) reaches the target."""
    panda = load_panda()
    cb = CollisionCallback(world)
    fk = symbolic_fk(panda, HAND_FRAME, task.cup.placement)
    margin = task.tolerances.collision_margin
    r = solve_cup_ik(fk, task.target.position, task.target.configuration + 0.05, panda.lower, panda.upper,
                     yaw=task.target.yaw, constraint=lambda q: cb(q), constraint_lower=margin)
    assert r.success, r
    assert task.reached(r.q) and world.is_collision_free(r.q, margin - 1e-6)


def test_to_dict_round_trip(task):
    again = parse_task(task.to_dict(), "round-trip")
    assert again.to_dict() == task.to_dict()


# ----------------------------------------------------------------------------- bad files


def _edit(raw: dict, path: str, value) -> dict:
    data = copy.deepcopy(raw)
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("colour", "red", r"unknown key 'colour'"),
        ("box.colour", "red", r"unknown key box\.'colour'"),
        ("cup.handle", True, r"unknown key cup\.'handle'"),
        ("dt", -0.1, r"dt must be > 0"),
        ("kind", "point2d", r"kind must be 'panda'"),
        ("box.open_sides", ["+w"], r"box\.open_sides\[0\]"),
        ("box.inner_size", [0.2, 0.2], r"box\.inner_size must be a list of 3 numbers"),
        ("obstacles.1.size", [0.1, -0.1, 0.2], r"obstacles\[1\]\.size\[1\] must be > 0"),
        ("obstacles.1.name", "box_top", r"obstacles\[1\]\.name = 'box_top' is reserved"),
        ("cup.forward", [1.0, 0.0, 0.0], r"cup\.forward .* orthogonal to cup\.axis"),
        ("cup.radius", "big", r"cup\.radius must be a number"),
        ("target.position", [0.6, 0.0, 1.0], r"target\.position .* does not fit inside the box"),
        ("tolerances.tilt", 2.0, r"tolerances\.tilt must be < pi/2"),
        ("query_region", {"lower": [-5.0] * 7}, r"query_region: joint 0 range"),
        ("demonstrations.starts.1", [0.0] * 6, r"demonstrations\.starts\[1\] must be a list of 7 numbers"),
        ("rollout", {"max_time": 1e9}, r"rollout\.max_time / dt = .* more than the limit 200000"),
    ],
)
def test_bad_values_name_the_key(raw, path, value, message):
    with pytest.raises(TaskError, match=message) as info:
        parse_task(_edit(raw, path, value), "bad.toml")
    assert str(info.value).startswith("bad.toml: ")


def test_missing_key_is_named(raw):
    data = copy.deepcopy(raw)
    del data["cup"]["radius"]
    with pytest.raises(TaskError, match=r"missing key cup\.radius"):
        parse_task(data, "bad.toml")


def test_start_outside_joint_limits_is_named(raw):
    starts = copy.deepcopy(raw["demonstrations"]["starts"])
    starts[3][3] = 0.5
    with pytest.raises(TaskError, match=r"demonstrations\.starts\[3\]: panda_joint4 = 0\.5000 rad outside its limits"):
        parse_task(_edit(raw, "demonstrations.starts", starts), "bad.toml")


def test_start_not_upright_is_named(raw):
    starts = copy.deepcopy(raw["demonstrations"]["starts"])
    starts[2] = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]  # hand pointing down
    with pytest.raises(TaskError, match=r"demonstrations\.starts\[2\]: cup not upright \(tilt 1\.57"):
        parse_task(_edit(raw, "demonstrations.starts", starts), "bad.toml")


def test_start_in_collision_names_the_bodies(raw, task):
    """Move the post onto the cup of start 0."""
    cup_position = task.cup_pose(task.starts[0])[0]
    data = copy.deepcopy(raw)
    post = next(o for o in data["obstacles"] if o["name"] == "post")
    post["position"] = [float(cup_position[0]), float(cup_position[1]), post["position"][2]]
    with pytest.raises(TaskError, match=r"demonstrations\.starts\[0\]: in collision between \w+ and post"):
        task_from_dict(data, "bad.toml")


def test_bad_goal_configuration_is_named(raw, task):
    data = _edit(raw, "target.configuration", task.starts[0].tolist())
    with pytest.raises(TaskError, match=r"target\.configuration puts the cup .* from target\.position"):
        parse_task(data, "bad.toml")


def test_reached_and_box_helpers(task):
    assert task.reached(task.target.configuration)
    assert not task.reached(task.starts[0])
    for side in task.box.open_sides:
        n = task.box.outward_normal(side)
        assert np.linalg.norm(n) == pytest.approx(1.0) and n[2] == 0.0
    wall = next(w for w in task.box.walls() if w.name == "box_top")
    centre = wall.position
    assert wall.signed_distance(centre[None])[0] == pytest.approx(-task.box.wall_thickness / 2)


def test_every_built_in_and_bench_panda_task_ships_its_held_out_starts_for_both_splits():
    """A task file edited without ``python bench/panda_held_out.py TASK`` would be judged by each machine's
    own IK solutions again: the package must ship the starts of the file as it is."""
    import dataclasses
    import sys
    from pathlib import Path

    from robot.panda.world import packaged_held_out_path
    from robot.tasks import load_task
    from robot.tasks.loader import builtin_task_names

    root = Path(__file__).resolve().parents[3]
    sys.path.insert(0, str(root / "bench"))
    from lc_runs import panda_test_seed

    names = [n for n in builtin_task_names() if n.startswith("panda")] + sorted(
        str(p) for p in (root / "bench" / "layouts").glob("panda_layout_*.toml"))
    assert len(names) >= 5
    for name in names:
        dev = load_task(name)
        for task in (dev, dataclasses.replace(dev, held_out_seed=panda_test_seed(dev.held_out_seed))):
            path = packaged_held_out_path(task)
            assert path.is_file(), f"{name}: no shipped held-out starts {path.name}; run bench/panda_held_out.py {name}"
            assert np.load(path).shape == (task.held_out_n, 7)

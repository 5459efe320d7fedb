"""The 2D task: loader, schema validation and geometry checked against brute force."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from models.errors import InvalidInputError

from robot.errors import TaskError
from robot.point2d.task import Point2DTask
from robot.point2d.task_file import parse_task
from robot.tasks import load_task
from robot.tasks import loader
from robot.point2d.held_out import held_out_starts
from robot.point2d.geometry import Rectangle

BUILTIN_2D = ["reach2d", "reach2d_corridor"]


def base_dict() -> dict:
    return {
        "name": "t",
        "kind": "point2d",
        "dt": 0.05,
        "region": {"low": [-1.0, -1.0], "high": [1.0, 1.0]},
        "goal": {"position": [0.8, 0.0], "tolerance": 0.05},
        "obstacles": [{"center": [0.0, 0.3], "half_size": [0.1, 0.3]}],
        "demonstrations": {"starts": [[-0.9, 0.8], [-0.9, -0.8]]},
    }


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


MINIMAL_TOML = """
name = "tmp"
kind = "point2d"
dt = 0.05
[region]
low  = [-1.0, -1.0]
high = [ 1.0,  1.0]
[goal]
position  = [0.8, 0.0]
tolerance = 0.05
[[obstacles]]
center    = [0.0, 0.3]
half_size = [0.1, 0.3]
[demonstrations]
starts = [[-0.9, 0.8], [-0.9, -0.8]]
"""


# ----------------------------------------------------------------------------- loader


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_load_builtin_by_name(name):
    task = load_task(name)
    assert isinstance(task, Point2DTask)
    assert task.name == name
    assert task.source == f"{name}.toml"
    assert task.state_dim == task.action_dim == 2


def test_builtin_names_list_files_and_aliases(monkeypatch):
    monkeypatch.setitem(loader.ALIASES, "r2", "reach2d")
    monkeypatch.setitem(loader.ALIASES, "ghost", "no_such_file")
    names = loader.builtin_task_names()
    assert {"reach2d", "reach2d_corridor", "r2"} <= set(names)
    assert "ghost" not in names  # an alias is listed only when its file exists


def test_alias_resolves_to_package_file(monkeypatch):
    monkeypatch.setitem(loader.ALIASES, "r2", "reach2d")
    assert load_task("r2") == load_task("reach2d")
    assert loader.ALIASES["panda"] == "panda_box"


def test_alias_with_missing_file(monkeypatch):
    monkeypatch.setitem(loader.ALIASES, "ghost", "no_such_file")
    with pytest.raises(TaskError,
                       match=r"'ghost' is an alias of 'no_such_file'.*no_such_file\.toml"):
        load_task("ghost")


def test_load_by_path_str_and_pathlib(tmp_path):
    p = write_toml(tmp_path / "mytask.toml", MINIMAL_TOML)
    a, b = load_task(str(p)), load_task(p)
    assert a == b
    assert a.name == "tmp"
    assert a.source == str(p)
    assert a.obstacles == (Rectangle((0.0, 0.3), (0.1, 0.3)),)
    # defaults of the optional tables
    assert a.teacher.margin == 0.05 and a.query_margin == 0.05 and a.held_out.n == 50


def test_builtin_file_equals_loaded_by_path():
    res = resources.files("robot.tasks") / "reach2d.toml"
    with resources.as_file(res) as p:
        assert load_task(p) == load_task("reach2d")


def test_missing_file_names_path_and_builtins(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(TaskError) as e:
        load_task(missing)
    assert str(missing) in str(e.value)
    assert "built-in tasks:" in str(e.value) and "reach2d_corridor" in str(e.value)
    with pytest.raises(TaskError, match="'no_such_task' not found"):
        load_task("no_such_task")


def test_unknown_kind(tmp_path):
    p = write_toml(tmp_path / "k.toml", MINIMAL_TOML.replace('"point2d"', '"hexapod"'))
    with pytest.raises(TaskError, match=r"unknown kind 'hexapod'.*panda, point2d"):
        load_task(p)


def test_missing_kind(tmp_path):
    p = write_toml(tmp_path / "k.toml", MINIMAL_TOML.replace('kind = "point2d"', ""))
    with pytest.raises(TaskError, match="missing key 'kind'"):
        load_task(p)


def test_kind_whose_module_fails_to_import(tmp_path, monkeypatch):
    monkeypatch.setitem(loader.TASK_KINDS, "ghost", "robot.tasks.no_such_module:Ghost")
    p = write_toml(tmp_path / "g.toml", MINIMAL_TOML.replace('"point2d"', '"ghost"'))
    with pytest.raises(TaskError, match="robot.tasks.no_such_module:Ghost"):
        load_task(p)


def test_invalid_toml(tmp_path):
    p = write_toml(tmp_path / "bad.toml", "kind = [unclosed")
    with pytest.raises(TaskError, match=r"bad.toml: invalid TOML"):
        load_task(p)


def test_toml_nan_is_rejected_with_key(tmp_path):
    p = write_toml(tmp_path / "n.toml", MINIMAL_TOML.replace("dt = 0.05", "dt = nan"))
    with pytest.raises(TaskError, match=r"n.toml: dt must be finite"):
        load_task(p)


def test_unknown_key_in_file(tmp_path):
    p = write_toml(tmp_path / "u.toml", MINIMAL_TOML + "\n[teacher]\nmargn = 0.1\n")
    with pytest.raises(TaskError, match=r"unknown key teacher\.'margn'"):
        load_task(p)


# ----------------------------------------------------------------------------- validation


def mutate(path: str, value):
    """Return a copy of base_dict with ``a.b[0].c`` set (``DELETE`` removes it)."""
    d = copy.deepcopy(base_dict())
    keys = path.replace("[", ".").replace("]", "").split(".")
    node = d
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
    last = keys[-1]
    if value is DELETE:
        del node[last]
    elif last.isdigit():
        node[int(last)] = value
    else:
        node[last] = value
    return d


DELETE = object()

INVALID = [
    ("extra", 1, r"unknown key 'extra'"),
    ("goal.radius", 0.1, r"unknown key goal\.'radius'"),
    ("obstacles[0].angle", 0.0, r"unknown key obstacles\[0\]\.'angle'"),
    ("query.clearance", 0.1, r"unknown key query\.'clearance'"),
    ("held_out.count", 3, r"unknown key held_out\.'count'"),
    ("goal", DELETE, r"missing key goal"),
    ("goal.tolerance", DELETE, r"missing key goal\.tolerance"),
    ("obstacles[0].half_size", DELETE, r"missing key obstacles\[0\]\.half_size"),
    ("kind", "panda", r"kind must be 'point2d'"),
    ("name", "", r"name must be a non-empty string"),
    ("dt", 0.0, r"dt must be > 0"),
    ("dt", -0.1, r"dt must be > 0"),
    ("dt", math.nan, r"dt must be finite"),
    ("dt", "0.05", r"dt must be a number"),
    ("dt", True, r"dt must be a number"),
    ("region.low", [1.0, -1.0], r"region\.low\[0\] = 1\.0 must be < region\.high\[0\]"),
    ("region.high", [1.0, -1.0], r"region\.low\[1\] = -1\.0 must be < region\.high\[1\]"),
    ("region.low", [-1.0, -1.0, 0.0], r"region\.low must be a list of 2 numbers"),
    ("region.high", [1.0, math.inf], r"region\.high\[1\] must be finite"),
    ("goal.position", [0.8], r"goal\.position must be a list of 2 numbers"),
    ("goal.position", [1.5, 0.0], r"goal\.position = \[1\.5, 0\.0\] is outside the region"),
    ("goal.position", [0.0, 0.3], r"goal\.position = \[0\.0, 0\.3\] is inside obstacles\[0\]"),
    ("goal.position", [0.13, 0.3],
     r"goal\.position .* within teacher\.margin = 0\.05 of obstacles\[0\]"),
    ("goal.tolerance", 0.0, r"goal\.tolerance must be > 0"),
    ("obstacles", {"center": [0, 0]}, r"obstacles must be an array of tables"),
    ("obstacles[0].half_size", [0.1, 0.0], r"obstacles\[0\]\.half_size\[1\] must be > 0"),
    ("obstacles[0].half_size", [-0.1, 0.3], r"obstacles\[0\]\.half_size\[0\] must be > 0"),
    ("obstacles[0].center", [0.0, math.nan], r"obstacles\[0\]\.center\[1\] must be finite"),
    ("demonstrations.starts[1]", [0.05, 0.1],
     r"demonstrations\.starts\[1\] = \[0\.05, 0\.1\] is inside obstacles\[0\]"),
    ("demonstrations.starts[0]", [-1.2, 0.0],
     r"demonstrations\.starts\[0\] = \[-1\.2, 0\.0\] is outside the region"),
    ("demonstrations.starts[1]", [0.5], r"demonstrations\.starts\[1\] must be a list of 2"),
    ("demonstrations.starts", [0.5, 0.5], r"demonstrations\.starts\[0\] must be a list of 2"),
    ("demonstrations.starts", "x", r"demonstrations\.starts must be a list"),
    ("demonstrations.starts", [], r"demonstrations\.starts is empty; .* omits \[demonstrations\]"),
    ("teacher.margin", -0.01, r"teacher\.margin must be >= 0"),
    ("teacher.speed", 0.0, r"teacher\.speed must be > 0"),
    ("teacher.noise", -1.0, r"teacher\.noise must be >= 0"),
    ("rollout.max_time", 0.01, r"rollout\.max_time = 0\.01 must be >= dt"),
    ("rollout.max_speed", 0.0, r"rollout\.max_speed must be > 0"),
    ("query.margin", -0.1, r"query\.margin must be >= 0"),
    ("held_out.n", 0, r"held_out\.n must be >= 1"),
    ("held_out.n", 2.5, r"held_out\.n must be an integer"),
    ("teacher", 3, r"teacher must be a table"),
]


@pytest.mark.parametrize("path,value,message", INVALID,
                         ids=[f"{p}=<deleted>" if v is DELETE else f"{p}={v!r}" for p, v, _ in INVALID])
def test_validation_errors_name_the_key(path, value, message):
    with pytest.raises(TaskError, match=r"^src\.toml: " + message):
        parse_task(mutate(path, value), "src.toml")


def test_task_error_is_a_value_error():
    with pytest.raises(ValueError):
        parse_task(mutate("dt", 0.0), "x")


def test_base_dict_is_valid_and_round_trips():
    task = parse_task(base_dict(), "b")
    assert parse_task(task.to_dict(), "again") == task
    for name in BUILTIN_2D:
        t = load_task(name)
        assert parse_task(t.to_dict(), "again") == t


def test_a_task_without_demonstrations_has_no_starts_and_round_trips():
    d = base_dict()
    del d["demonstrations"]
    task = parse_task(d, "recorded")
    assert task.starts.shape == (0, 2) and parse_task(task.to_dict(), "again") == task
    with pytest.raises(TaskError, match=r"^task 't' has no \[demonstrations\] starts: a simulated run needs them"):
        task.simulation_starts()


def test_obstacle_free_task_is_allowed():
    d = base_dict()
    del d["obstacles"]
    task = parse_task(d, "free")
    assert task.obstacles == ()
    assert task.signed_distance(np.zeros((3, 2))).shape == (3, 0)
    assert np.all(task.clearance(np.zeros((3, 2))) == np.inf)


# ----------------------------------------------------------------------------- geometry


def boundary_points(rect: Rectangle, n_per_side: int = 2000) -> np.ndarray:
    c, h = np.asarray(rect.center), np.asarray(rect.half_size)
    t = np.linspace(-1.0, 1.0, n_per_side)
    sides = [np.stack([t, -np.ones_like(t)], 1), np.stack([t, np.ones_like(t)], 1),
             np.stack([-np.ones_like(t), t], 1), np.stack([np.ones_like(t), t], 1)]
    return c + h * np.concatenate(sides)


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_signed_distance_matches_dense_boundary(name):
    task = load_task(name)
    g = np.linspace(-1.2, 1.2, 241)
    X = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    sd = task.signed_distance(X)
    assert sd.shape == (len(X), len(task.obstacles))
    for j, rect in enumerate(task.obstacles):
        B = boundary_points(rect)
        spacing = 2 * max(rect.half_size) / 1999
        d, _ = cKDTree(B).query(X)  # distance to the nearest sampled boundary point
        inside = np.all(np.abs(X - rect.center) < rect.half_size, axis=1)
        brute = np.where(inside, -d, d)
        np.testing.assert_allclose(sd[:, j], brute, atol=spacing)
    np.testing.assert_allclose(task.clearance(X), sd.min(axis=1))


def test_signed_distance_hand_checked():
    task = parse_task(base_dict(), "b")  # one box: center (0, 0.3), half (0.1, 0.3)
    pts = np.array([[0.0, 0.3], [0.5, 0.3], [0.2, 0.7], [0.0, 0.55], [0.1, 0.0]])
    want = [-0.1, 0.4, math.hypot(0.1, 0.1), -0.05, 0.0]
    np.testing.assert_allclose(task.signed_distance(pts)[:, 0], want, atol=1e-12)
    assert task.signed_distance(pts[1]).shape == (1,)
    assert task.clearance(pts[1]) == pytest.approx(0.4)


def test_is_free_region_and_margin():
    task = parse_task(base_dict(), "b")
    pts = np.array([[0.5, 0.3], [0.13, 0.3], [1.01, 0.0], [1.0, 1.0], [0.05, 0.3]])
    np.testing.assert_array_equal(task.is_free(pts), [True, True, False, True, False])
    np.testing.assert_array_equal(task.is_free(pts, margin=0.05), [True, False, False, True, False])
    assert task.is_free(np.array([0.5, 0.3])) is True
    with pytest.raises(InvalidInputError, match=r"\(N, 2\)"):
        task.is_free(np.zeros((3, 3)))


def test_reached_and_distance_to_goal():
    task = load_task("reach2d")
    g = task.goal_position
    assert task.reached(g + [0.049, 0.0]) and not task.reached(g + [0.051, 0.0])
    np.testing.assert_allclose(task.distance_to_goal(np.array([g, g + [0.3, 0.4]])), [0.0, 0.5])


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_sample_free_is_uniform_on_the_free_set(name):
    task = load_task(name)
    rng = np.random.default_rng(1)
    X = task.sample_free(4000, rng, margin=0.05)
    assert X.shape == (4000, 2)
    assert np.all(task.is_free(X, 0.05))
    # brute force: mean of a dense grid of the free set (the uniform mean)
    g = np.linspace(-1, 1, 401)
    G = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    G = G[task.is_free(G, 0.05)]
    np.testing.assert_allclose(X.mean(axis=0), G.mean(axis=0), atol=4 * 0.6 / math.sqrt(4000))
    # quadrant frequencies vs free-area fractions
    for sx in (-1, 1):
        for sy in (-1, 1):
            frac_x = np.mean((np.sign(X[:, 0]) == sx) & (np.sign(X[:, 1]) == sy))
            frac_g = np.mean((np.sign(G[:, 0]) == sx) & (np.sign(G[:, 1]) == sy))
            assert abs(frac_x - frac_g) < 4 * 0.5 / math.sqrt(4000)
    # default margin is the query margin; same seed -> same points
    np.testing.assert_array_equal(task.sample_free(10, np.random.default_rng(3)),
                                  task.sample_free(10, np.random.default_rng(3), task.query_margin))


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_held_out_starts_fixed_and_feasible(name):
    task = load_task(name)
    S = held_out_starts(task)
    assert S.shape == (task.held_out.n, 2) and len(S) >= 50
    assert not S.flags.writeable
    np.testing.assert_array_equal(S, held_out_starts(load_task(name), 50, 0))
    assert np.all(task.is_free(S, task.teacher.margin))
    assert np.all(task.distance_to_goal(S) > task.held_out.min_goal_distance)
    assert len(np.unique(S, axis=0)) == len(S)
    other = held_out_starts(task, seed=1)
    assert not np.array_equal(other, S)
    assert held_out_starts(task, n=80).shape == (80, 2)


@pytest.mark.parametrize("name", BUILTIN_2D)
def test_free_space_is_connected_by_flood_fill(name):
    """Brute force: label the grid cells with clearance >= the teacher margin."""
    task = load_task(name)
    g = np.linspace(-1, 1, 301)
    G = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    free = task.is_free(G, task.teacher.margin).reshape(len(g), len(g))
    _, n_components = ndimage.label(free)
    assert n_components == 1


def test_reach2d_layout_like_fig3():
    task = load_task("reach2d")
    assert tuple(task.region.low) == (-1.0, -1.0) and tuple(task.region.high) == (1.0, 1.0)
    assert task.goal[0] > 0.5
    assert 2 <= len(task.obstacles) <= 3
    assert 2 <= len(task.starts) <= 3 and np.all(task.starts[:, 0] < -0.5)
    # every obstacle lies between the starts and the goal (in x)
    for o in task.obstacles:
        assert task.starts[:, 0].max() < o.center[0] < task.goal[0]


def test_tomls_parse_with_tomllib():
    for name in BUILTIN_2D:
        text = (resources.files("robot.tasks") / f"{name}.toml").read_text()
        assert tomllib.loads(text)["kind"] == "point2d"


def test_a_kind_that_is_not_a_string_is_a_clean_task_error():
    from robot.errors import TaskError
    from robot.tasks.loader import task_from_dict

    with pytest.raises(TaskError, match=r"unknown kind \['point2d'\]"):
        task_from_dict({"kind": ["point2d"]}, "fuzzed.toml")

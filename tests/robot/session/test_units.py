"""Unit invariance: the same task and demonstrations in two length units give the same session, scaled."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w

from models.errors import InvalidInputError
from robot.point2d.world import Point2DWorld
from robot.session import Session, SessionSettings
from robot.session.demo_bytes import npz_bytes
from robot.tasks import load_task
from robot.units import LengthUnit

SCALES = (25.0, 0.025)  # a task in millimetres-like and in metres-like numbers (ratio 1000)
FAST = SessionSettings(n_components=8, q_components=3)


@pytest.fixture(scope="module")
def base():
    return load_task("reach2d")


@pytest.fixture(scope="module")
def demos(base):
    """The teacher's demonstrations of the base task (length unit 1) from its starts and one more start."""
    world = Point2DWorld(base, seed=0)
    return [world.demonstrate(s) for s in list(base.starts) + [np.array([-0.5, -0.9])]]


def _write(folder, task, demos, s):
    folder.mkdir()
    path = folder / "task.toml"
    path.write_text(tomli_w.dumps(task.scaled(s).to_dict()), encoding="utf-8")
    files = []
    for i, d in enumerate(demos):
        f = folder / f"demo{i}.npz"
        f.write_bytes(npz_bytes(d.states * s, d.actions * s))
        files.append(f)
    return path, files


def test_scaled_task_has_the_scaled_length_unit_and_the_same_model_task(base):
    for s in SCALES:
        t = base.scaled(s)
        assert t.length_unit == pytest.approx(s * base.length_unit, rel=1e-15)
        model = Point2DWorld(t).task
        assert np.allclose(model.low, base.low, rtol=1e-14) and np.allclose(model.high, base.high, rtol=1e-14)
        assert model.goal_tolerance == pytest.approx(base.goal_tolerance, rel=1e-14)
        assert model.rollout.max_speed == pytest.approx(base.rollout.max_speed, rel=1e-14)
        assert model.teacher.speed == pytest.approx(base.teacher.speed, rel=1e-14)
        assert model.dt == base.dt and model.rollout.max_time == base.rollout.max_time


def test_a_session_in_two_units_gives_the_same_verdicts_and_queries_scaled(tmp_path, base, demos):
    out = {}
    for s in SCALES:
        path, files = _write(tmp_path / f"s{s}", base, demos, s)
        session = Session.create(tmp_path / f"s{s}" / "session", path, demos=files[:2], settings=FAST)
        first = session.next_queries(k=2, figure=False)
        added = session.add_files(files[2:])
        second = session.next_queries(k=2, figure=False)
        out[s] = (first, added, second, session.status())
    (f1, a1, n1, st1), (f2, a2, n2, st2) = (out[s] for s in SCALES)
    for x, y in ((f1, f2), (n1, n2)):
        q1, q2 = np.asarray(x.queries) / SCALES[0], np.asarray(y.queries) / SCALES[1]
        assert np.allclose(q1, q2, rtol=0, atol=1e-6), (q1, q2)  # the task's own extent is 1 here
        assert x.predicted_success == y.predicted_success and x.would_stop == y.would_stop
        assert np.allclose(x.scores, y.scores, rtol=1e-6, atol=1e-9)
    assert a1.predicted_success == a2.predicted_success and a1.would_stop == a2.would_stop
    assert a1.n_components == a2.n_components
    assert np.allclose(np.asarray(st1.last_queries) / SCALES[0], np.asarray(st2.last_queries) / SCALES[1], atol=1e-6)


def test_length_unit_conversions_round_trip_and_refuse_bad_units(demos):
    u = LengthUnit(40.0)
    d = demos[0]
    back = u.demonstration_to_model(u.demonstration_to_task(d))
    assert np.allclose(back.states, d.states, rtol=1e-15) and np.allclose(back.actions, d.actions, rtol=1e-15)
    assert np.allclose(u.to_task(u.to_model([1.0, -2.0])), [1.0, -2.0])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidInputError, match="length unit"):
            LengthUnit(bad)


def test_the_exported_policy_is_the_executed_policy_in_the_task_files_units(tmp_path, base, demos):
    from models.poe import ProductOfExperts
    from models.policy_file import load_policy

    s = SCALES[0]
    path, files = _write(tmp_path / "e", base, demos, s)
    for stabilizer in ("calibrated", "goal-anchored-local", "fixed"):
        session = Session.create(tmp_path / "e" / stabilizer, path, demos=files,
                                 settings=SessionSettings(n_components=8, stabilizer=stabilizer))
        loaded = load_policy(session.export_policy())
        learner = session.learner()
        rng = np.random.default_rng(0)
        ball = learner.goal_ball  # the final approach: states inside it too
        assert ball is not None and loaded.poe.goal_ball.radius == ball.radius
        near = learner.world.units.to_task(ball.goal + ball.radius * rng.uniform(-0.7, 0.7, size=(50, 2)))
        x = np.vstack([rng.uniform(session.task.low, session.task.high, size=(50, 2)), near])
        want = learner.world.units.to_task(learner.poe.predict(learner.world.units.to_model(x)))
        assert not np.allclose(want, learner.world.units.to_task(
            ProductOfExperts(learner.policy, learner.tracker).predict(learner.world.units.to_model(x))))
        assert loaded.stabilizer == learner.stabilizer_used == stabilizer
        assert loaded.length_unit == s
        assert np.allclose(loaded.predict(x), want, rtol=1e-12, atol=1e-12 * s)


def test_load_policy_names_the_problem(tmp_path):
    from models.policy_file import load_policy

    with pytest.raises(InvalidInputError, match="cannot read"):
        load_policy(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{", encoding="utf-8")
    with pytest.raises(InvalidInputError, match="not a JSON policy file"):
        load_policy(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"format": "something else"}', encoding="utf-8")
    with pytest.raises(InvalidInputError, match="not an active-bgmm-policy file"):
        load_policy(tmp_path / "other.json")
    (tmp_path / "short.json").write_text('{"format": "active-bgmm-policy", "version": 1}', encoding="utf-8")
    with pytest.raises(InvalidInputError, match="missing field"):
        load_policy(tmp_path / "short.json")



def test_load_policy_names_a_bad_goal_ball_or_local_inflation(tmp_path, base, demos):
    import json

    from models.policy_file import load_policy

    path, files = _write(tmp_path / "b", base, demos, SCALES[0])
    session = Session.create(tmp_path / "b" / "s", path, demos=files,
                             settings=SessionSettings(n_components=8, stabilizer="goal-anchored-local"))
    good = json.loads(session.export_policy().read_text(encoding="utf-8"))
    cases = [({"goal_ball": {"goal": [0.0, 0.0, 0.0], "radius": 0.1, "rate": 1.0}}, "goal ball's goal"),
             ({"goal_ball": {"goal": [0.0, 0.0], "radius": -0.1, "rate": 1.0}}, "goal ball radius"),
             ({"goal_ball": {"goal": [0.0, 0.0], "radius": 0.1}}, "missing field"),
             ({"tracker": good["tracker"] | {"local_inflation": -1.0}}, "inflation"),
             ({"tracker": {"goal": good["tracker"]["goal"], "dt": good["tracker"]["dt"], "gain": good["tracker"]["gain"],
                           "kind": "fixed", "covariance": [[1.0, 0.0], [0.0, 1.0]], "local_inflation": 15.0}},
              "local_inflation needs a calibrated tracker")]
    for i, (change, message) in enumerate(cases):
        (tmp_path / f"c{i}.json").write_text(json.dumps(good | change), encoding="utf-8")
        with pytest.raises(InvalidInputError, match=message):
            load_policy(tmp_path / f"c{i}.json")


def test_the_guides_numpy_reading_of_the_exported_file_is_the_executed_policy(tmp_path, base, demos, monkeypatch):
    """docs/guide.md's snippet, run on an exported file, gives load_policy's actions, in and out of the goal ball."""
    import re
    from pathlib import Path

    from models.policy_file import load_policy

    text = (Path(__file__).resolve().parents[3] / "docs" / "guide.md").read_text(encoding="utf-8")
    code = re.search(r"from the JSON alone.*?```python\n(.*?)```", text, re.S).group(1)
    path, files = _write(tmp_path / "g", base, demos, SCALES[0])
    session = Session.create(tmp_path / "g" / "s", path, demos=files,
                             settings=SessionSettings(n_components=8, stabilizer="goal-anchored-local"))
    exported = session.export_policy()
    loaded = load_policy(exported)
    monkeypatch.chdir(exported.parent)
    scope = {}
    exec(code.replace('open("policy.json")', f"open({exported.name!r})"), scope)
    ball, u = loaded.poe.goal_ball, loaded.length_unit
    assert ball is not None and loaded.poe.tracker.inflation > 0
    rng = np.random.default_rng(3)
    x = np.vstack([rng.uniform(session.task.low, session.task.high, size=(20, 2)),
                   u * (ball.goal + ball.radius * rng.uniform(-0.7, 0.7, size=(20, 2)))])
    got = np.array([scope["action"](xi) for xi in x])
    assert np.allclose(got, loaded.predict(x), rtol=1e-9, atol=1e-9 * u)

"""One home for each model setting: :class:`robot.session.SessionSettings`, its defaults from :mod:`planner.defaults`.

The flags of both command lines are built from the settings' fields, so their defaults, ranges and
help texts cannot drift apart; the values repeated in modules that other code owns are checked here.
"""

from __future__ import annotations

import argparse
import inspect
import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

import run_queries
from models.errors import InvalidInputError
from planner import defaults
from robot.session.cli import CREATE_SETTINGS, session_parser
from robot.session.settings import SessionSettings, add_settings_arguments, flag_name, settings_from_args

ROOT = Path(__file__).resolve().parents[3]
FIELDS = {f.name: f for f in fields(SessionSettings)}


def _actions(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions}


def _create_parser() -> argparse.ArgumentParser:
    sub = next(a for a in session_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["create"]


@pytest.mark.parametrize("parser, names, own", [
    # the flat run's --n-queries counts the queries it prints (the settings' is at least 3), its --strategy
    # takes several names
    (run_queries._parser(), run_queries.RUN_SETTINGS, {"n_queries", "strategy"}),
    (_create_parser(), CREATE_SETTINGS, set()),
], ids=["run", "session create"])
def test_every_settings_flag_defaults_to_the_fields_default(parser, names, own):
    actions = _actions(parser)
    assert set(actions) & set(FIELDS) == set(names) | own  # every other flag named like a setting is one
    for name in names:
        action = actions[name]
        flag = FIELDS[name].metadata["type"] is bool  # --NAME / --no-NAME
        assert action.option_strings == [flag_name(name)] + ([flag_name(name).replace("--", "--no-")] if flag else [])
        assert action.default == FIELDS[name].default, name
        assert action.type is (None if flag else FIELDS[name].metadata["type"]), name
        default = "the task kind's" if FIELDS[name].default is None else f"{FIELDS[name].default:g}"
        assert f"(default {default})" in action.help or f"(default: {default}" in action.help, action.help


def test_the_defaults_are_planner_defaults_and_the_learners():
    from planner.loop import ActiveLearner

    own = {"seed": defaults.SEED, "n_queries": defaults.N_QUERIES, "batch": defaults.BATCH,
           "stop_at": defaults.STOP_AT, "max_reproduction_error": defaults.MAX_REPRODUCTION_ERROR,
           "beta": defaults.BETA, "prune_dof": defaults.PRUNE_DOF, "tolerance": defaults.TOLERANCE}
    assert {name: FIELDS[name].default for name in own} == own
    assert {f.name for f in fields(SessionSettings) if f.default is not None} == set(own)
    learner = inspect.signature(ActiveLearner).parameters
    for name in ("seed", "n_queries", "batch", "stop_at", "max_reproduction_error"):
        assert learner[name].default == own[name], name


def test_the_values_repeated_in_modules_owned_elsewhere_agree():
    """Literals of modules this layer does not own (each should import :mod:`planner.defaults` instead)."""
    from models.bgmm import BGMMPolicy
    from robot.panda.problem import panda_problem
    from robot.point2d.problem import point2d_problem
    from robot.session.demo_files import DemonstrationReader

    # models/ may not import planner/ (the layers), so the BGMM repeats the number
    assert inspect.signature(BGMMPolicy).parameters["prune_dof"].default == defaults.PRUNE_DOF
    for problem in (point2d_problem, panda_problem):
        assert inspect.signature(problem).parameters["beta"].default == defaults.BETA
    assert inspect.signature(DemonstrationReader).parameters["tolerance"].default == defaults.TOLERANCE


def test_every_field_has_a_help_text_and_a_check():
    for f in fields(SessionSettings):
        assert f.metadata["help"], f.name
        assert f.metadata["type"] in (int, float, str, bool), f.name


@pytest.mark.parametrize("field, value, message", [
    ("stop_at", 0.0, "stop_at must be in (0, 1], got 0.0"),
    ("prune_dof", -1.0, "prune_dof must be in [0, 1e+06], got -1.0"),
    ("tolerance", float("inf"), "tolerance must be finite"),
    ("n_queries", 0, "n_queries must be in [1, 100], got 0"),
    ("seed", 1.5, "seed must be an integer, got 1.5"),
    ("beta", "1", "beta must be a number, got '1'"),
    ("stabilizer", "loose", "stabilizer must be one of auto, calibrated"),
    ("strategy", "bogus", "unknown strategy 'bogus'"),
    ("fit_seeds", 0, "fit_seeds must be in [1, 20], got 0"),
    ("fit_seeds", 21, "fit_seeds must be in [1, 20], got 21"),
    ("fit_warm", 1, "fit_warm must be true or false, got 1"),
    ("fit_warm", "yes", "fit_warm must be true or false, got 'yes'"),
])
def test_each_field_is_range_checked(field, value, message):
    with pytest.raises(InvalidInputError, match=message.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]").replace("+", r"\+")):
        SessionSettings(**{field: value})


def test_a_strategy_alias_is_stored_resolved_and_none_means_the_kinds():
    assert SessionSettings(strategy="active").strategy == "paper"
    assert SessionSettings().strategy is None and SessionSettings().n_components is None


def test_settings_from_args_names_the_flag_and_keeps_the_other_defaults():
    p = argparse.ArgumentParser()
    add_settings_arguments(p, ("stop_at", "max_reproduction_error"))
    assert settings_from_args(p.parse_args([]), ("stop_at",)) == SessionSettings()
    s = settings_from_args(p.parse_args(["--stop-at", "0.5"]), ("stop_at",), seed=3)
    assert (s.stop_at, s.seed, s.tolerance) == (0.5, 3, defaults.TOLERANCE)
    with pytest.raises(InvalidInputError, match=r"^--max-reproduction-error must be in \(0, 1000\], got 0.0$"):
        settings_from_args(p.parse_args(["--max-reproduction-error", "0"]), ("stop_at", "max_reproduction_error"))
    with pytest.raises(KeyError, match="no setting 'stop'"):
        add_settings_arguments(p, ("stop",))


def test_the_fit_warm_flag_sets_true_false_or_leaves_the_kinds():
    p = argparse.ArgumentParser()
    add_settings_arguments(p, ("fit_warm",))
    for argv, want in (([], None), (["--fit-warm"], True), (["--no-fit-warm"], False)):
        assert settings_from_args(p.parse_args(argv), ("fit_warm",)).fit_warm is want


def test_the_strategy_flag_lists_every_strategy():
    from planner.strategies import STRATEGIES

    help_text = _actions(run_queries._parser())["strategy"].help
    assert all(name in help_text for name in STRATEGIES), help_text


def test_building_the_parsers_imports_neither_numpy_nor_casadi():
    code = ("import json, sys, run_queries\n"
            "run_queries._parser().format_help()\n"
            "print(json.dumps(sorted(m for m in ('numpy', 'casadi', 'sklearn', 'models') if m in sys.modules)))\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []

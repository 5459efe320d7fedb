#!/usr/bin/env python
"""Where should the next demonstration be given? Fit the BGMM policy, plan queries, run the loop.

Examples::

    python run_queries.py                                  # 2D task: fit, plan the next query, figures
    python run_queries.py --iterations 10 --strategy both --repeats 5   # the default strategy and random
    python run_queries.py --iterations 10 --strategy paper,coverage,random --until
    python run_queries.py --task panda --n-queries 3
    python run_queries.py --task my_layout.toml --json
"""

from __future__ import annotations

import os

# Tiny matrices everywhere: BLAS threads only contend (set before numpy loads).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

__all__ = ["main", "cli", "rounds_done"]

#: Upper bounds of the flags whose value sets a run's time or memory.
MAX_ITERATIONS = 10_000
MAX_REPEATS = 1_000
MAX_JOBS = 256
INTERRUPTED = 130


def rounds_done(folder: Path) -> int:
    """Rounds committed in a session or experiment folder (:func:`robot.experiment.rounds_done`)."""
    from robot.experiment import rounds_done as count

    return count(folder)


#: The :class:`~robot.session.SessionSettings` fields that the flat run sets (flags of the same names).
RUN_SETTINGS = ("seed", "batch", "stop_at", "stabilizer", "n_components", "q_components", "beta", "prune_dof",
                "fit_seeds", "fit_warm")


def _parser() -> argparse.ArgumentParser:
    from robot.session.settings import add_settings_arguments

    p = argparse.ArgumentParser(
        prog="run-queries",
        description="Active learning of BGMM control policies: plan where the next demonstration should be given.",
    )
    p.add_argument("--task", default="reach2d", help="built-in task name (reach2d, reach2d_corridor, panda) or a TOML path")
    p.add_argument("--n-queries", type=int, default=1, help="queries to return per round (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<task>-<timestamp>)")
    p.add_argument("--iterations", type=int, default=0, help="rounds of query -> demonstration -> refit (default 0: plan only)")
    p.add_argument("--strategy", default=None,
                   help="query strategy, or several separated by commas: paper, random, coverage, rollout_uncertainty, frontier, staged, "
                        "visits, planned (planner.strategies.STRATEGIES); "
                        "'both' = the default and random (default: the task kind's own where it sets one, else "
                        "visits where the task has a planning model, else random; 'both' is then random and paper "
                        "where random is the default)")
    p.add_argument("--until", action="store_true",
                   help="end a run early at the first round whose stopping rule holds (predicted success >= --stop-at)")
    p.add_argument("--repeats", type=int, default=1, help="independent seeds per strategy: --seed, --seed + 1, ... (default 1)")
    add_settings_arguments(p.add_argument_group("model settings (robot.session.SessionSettings)"), RUN_SETTINGS,
                           help={"seed": "seed of the first repeat"})
    p.add_argument("--jobs", type=int, default=None,
                   help="cores for the q fit, the IPOPT starts and the Panda's model rollouts and start draws (default: all available; the same results, the model's rollout paths to rounding)")
    p.add_argument("--demos", type=Path, nargs="+", default=None, metavar="PATH",
                   help="recorded demonstrations (.npz / .csv files, or folders of them): fit on them and plan the "
                        "next queries, no simulated teacher (the output folder is a session, see 'session --help')")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue the simulated run in DIR up to --iterations rounds (its other settings are kept; "
                        "a different one given here is an error)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout instead of tables")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _strategies(spec: str | None, world) -> tuple[str, ...]:
    """The strategies of ``--strategy`` (:func:`planner.strategies.resolve_strategies`; ``world``: its class)."""
    from models.errors import InvalidInputError
    from planner.kinds import default_strategy
    from planner.strategies import resolve_strategies

    default = default_strategy(world)
    try:
        return (default,) if spec is None else resolve_strategies(spec, default)
    except InvalidInputError as exc:
        raise InvalidInputError(f"--strategy: {exc}") from None


def _error(msg: str) -> int:
    print(f"run-queries: error: {msg}", file=sys.stderr)
    return 2


def _settings(args) -> "SessionSettings":  # noqa: F821
    """The model settings of the flags, range-checked (:class:`robot.session.SessionSettings`)."""
    from robot.session.settings import settings_from_args

    return settings_from_args(args, RUN_SETTINGS, n_queries=max(args.n_queries, 3))


def _check_flags(args) -> None:
    """Every numeric flag of the flat run, before anything is created (named as on the command line)."""
    from robot.session.settings import check_int

    for flag, value, lo, hi in [("--iterations", args.iterations, 0, MAX_ITERATIONS),
                                ("--repeats", args.repeats, 1, MAX_REPEATS), ("--n-queries", args.n_queries, 1, 100)]:
        check_int(flag, value, lo, hi)
    if args.jobs is not None:
        check_int("--jobs", args.jobs, 1, MAX_JOBS)
    _settings(args)


def _interrupted(out: Path | None) -> int:
    from robot.experiment import rounds_done

    where = out if out is not None else "(none written)"
    n = rounds_done(out) if out is not None else 0
    print(f"\ninterrupted after {n} rounds; results in {where}", file=sys.stderr)
    return INTERRUPTED


def main(argv=None) -> int:
    """The command line (in this process): ``session ...`` subcommands, or the flat run."""
    from robot.supervisor import announce

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "session":
        from robot.session.cli import session_main

        return session_main(argv[1:], announce=announce, interrupted=_interrupted)
    args = _parser().parse_args(argv)
    state = {"out": None}
    try:
        return _run(args, state)
    except KeyboardInterrupt:
        return _interrupted(state["out"])


def _run(args, state: dict) -> int:
    from models.errors import ActiveBGMMError, InvalidInputError
    from robot import experiment
    from robot.supervisor import announce

    try:
        if args.resume is not None:
            return _resume(args, state)
        _check_flags(args)
        from robot.registry import resolve, task_kind
        from robot.tasks import load_task

        task = load_task(args.task)
        strategies = _strategies(args.strategy, resolve(task_kind(task.kind).world))
        if args.demos is not None:
            if args.iterations or args.repeats > 1 or len(strategies) > 1:
                raise InvalidInputError("--demos plans the next queries of one strategy: no --iterations, --repeats or "
                                        "several strategies (continue with 'run_queries.py session next/add')")
            from robot.session.demo_files import read_demonstrations

            read_demonstrations(args.demos, task, _settings(args).tolerance)  # every file checked before a folder is made
        elif callable(getattr(task, "simulation_starts", None)):
            task.simulation_starts()  # a simulated run needs starts: checked before a folder is made
        out = experiment.output_folder(args.out, task.name)
    except (ActiveBGMMError, ValueError) as exc:
        return _error(str(exc))
    state["out"] = out
    announce(out)
    if args.demos is not None:  # the output folder becomes a session fitted on the files
        from dataclasses import replace

        from robot.session.cli import plan_from_demos

        try:
            plan_from_demos(out, args.task, args.demos, replace(_settings(args), strategy=strategies[0]), args.n_queries,
                            figure=not args.no_figures, jobs=args.jobs, as_json=args.json)
        except ActiveBGMMError as exc:
            return _error(f"{exc} (session so far in {out})")
        return 0
    summary = {"task": task.name, "kind": task.kind, "runs": [],
               "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in ("demos", "resume")}}
    return _simulate(args, task, summary, experiment.new_runs(strategies, args.seed, args.repeats), out)


#: The flags ``--resume`` takes from its own command line; every other one is the run's saved setting.
RESUME_OVERRIDES = ("iterations", "until", "jobs", "json", "no_figures", "no_progress")


def _resume(args, state: dict) -> int:
    """``--resume DIR``: continue every (strategy, seed) run of a simulated experiment up to ``--iterations``."""
    from models.errors import ActiveBGMMError
    from robot import experiment
    from robot.supervisor import announce

    out = args.resume
    given = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "resume"}
    try:
        summary = experiment.load_summary(out)
        merged = argparse.Namespace(**experiment.resume_args(summary["args"], given, vars(_parser().parse_args([])),
                                                             RESUME_OVERRIDES))
        _check_flags(merged)
        task, runs = experiment.resume_runs(out, summary, jobs=merged.jobs)
    except (ActiveBGMMError, ValueError) as exc:
        return _error(f"--resume {out}: {exc}")
    summary["args"].update({key: getattr(args, key) for key in RESUME_OVERRIDES})  # what this command changed
    state["out"] = out
    announce(out)
    summary["runs"] = []
    return _simulate(merged, task, summary, runs, out)


def _simulate(args, task, summary: dict, runs: list, out: Path) -> int:
    """Run (or continue) the experiment's runs (:func:`robot.experiment.simulate`), then print its results."""
    from robot import experiment

    res = experiment.simulate(task, args.task, _settings(args), summary, runs, out, iterations=args.iterations,
                              n_queries=args.n_queries, until=args.until, jobs=args.jobs,
                              progress=not args.no_progress and not args.json, with_figures=not args.no_figures)
    if res.error is not None:
        print(f"run-queries: error: {res.error}", file=sys.stderr)
    if res.figure_error is not None:
        print(f"run-queries: warning: figures failed: {res.figure_error}", file=sys.stderr)
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        print()
    else:
        from robot.tables import print_experiment

        print_experiment(task, summary, out, table=args.iterations > 0 or len(summary["runs"]) > 1)
    return res.status


def cli(argv=None) -> int:
    """The console entry point: :func:`main` in a child process that a Ctrl-C stops at once
    (:func:`robot.supervisor.run_supervised`): on Ctrl-C it prints ``interrupted after N rounds; results
    in DIR`` (exit code 130, no traceback)."""
    from robot.supervisor import run_supervised

    return run_supervised(lambda: main(argv), _interrupted)


if __name__ == "__main__":
    sys.exit(cli())

"""Simulated experiments: runs of a task with the simulated teacher, one per ``(strategy, seed)``.

Every round is committed to the run's session folder (``sessions/<strategy>-seed<seed>/``, a
:class:`~robot.session.Session`) and to the experiment folder's ``history.json`` (one row per round) and
``queries.json`` (the summary: the task, the command line's settings, each run's rounds); a folder whose
runs stopped early is continued by :func:`resume_runs` and :func:`simulate`. Every file is written
atomically, so a killed experiment leaves a folder that loads.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

from robot.session.atomic import write_json_atomic

__all__ = ["Run", "Outcome", "output_folder", "new_runs", "load_summary", "resume_args", "resume_runs", "simulate", "round_result",
           "task_row", "figures", "rounds_done"]


class Run(NamedTuple):
    """One ``(strategy, seed)`` run of an experiment: new (``resumed`` is ``None``), or continued from its
    session folder (``resumed = (session, learner)``, ``rounds`` its committed rounds)."""

    strategy: str
    seed: int
    resumed: tuple | None = None
    rounds: tuple | list = ()


@dataclass
class Outcome:
    """What :func:`simulate` did: the ``summary`` written to ``queries.json``, the ``error`` that ended it
    early (its results so far kept), and why the figures failed (``figure_error``)."""

    summary: dict
    error: str | None = None
    figure_error: str | None = None
    learners: dict = field(default_factory=dict)

    @property
    def status(self) -> int:
        return 0 if self.error is None else 1


def output_folder(out: Path | None, task_name: str) -> Path:
    """Create an experiment's folder exclusively (default ``runs/<task>-<timestamp>``, ``-2`` ... if taken);
    an existing ``out`` must be an empty, writable folder.

    Raises:
        InvalidInputError: ``out`` is a file, holds results, or cannot be created.
    """
    from models.errors import InvalidInputError
    from robot.session.atomic import make_exclusive_dir

    try:
        if out is None:
            return make_exclusive_dir(Path("runs") / f"{task_name}-{time.strftime('%Y%m%d-%H%M%S')}")
        if out.exists() and not out.is_dir():
            raise InvalidInputError(f"--out {out} is a file, not a folder")
        if out.is_dir():
            if any(out.iterdir()):
                raise InvalidInputError(f"output folder {out} already holds results; choose another --out")
            probe = out / ".write-test"
            probe.touch()
            probe.unlink()
            return out
        out.mkdir(parents=True)
        return out
    except FileExistsError:
        raise InvalidInputError(f"output folder {out} was just created by another run; choose another --out") from None
    except OSError as exc:
        raise InvalidInputError(f"cannot create the output folder {out or 'runs/'}: {exc.strerror or exc}") from None


def new_runs(strategies: tuple[str, ...], seed: int, repeats: int) -> list[Run]:
    """The runs of a new experiment: each strategy with seeds ``seed, seed + 1, ..., seed + repeats - 1``."""
    return [Run(strategy, seed + r) for strategy in strategies for r in range(repeats)]


def load_summary(folder: Path) -> dict:
    """The ``queries.json`` of an experiment folder (its ``args``: the settings it was started with).

    Raises:
        SessionError: the folder holds no experiment summary.
    """
    from robot.errors import SessionError

    try:
        summary = json.loads((Path(folder) / "queries.json").read_text(encoding="utf-8"))
        if not isinstance(summary["args"], dict):
            raise TypeError("its args are not a table")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SessionError(f"not a run folder of run_queries.py ({exc})") from None
    return summary


def resume_args(saved: dict, given: dict, defaults: dict, keep: tuple[str, ...]) -> dict:
    """The arguments of a continued experiment: its ``saved`` ones (``defaults`` where it saved none), with
    ``given``'s values of ``keep``.

    Raises:
        InvalidInputError: another ``given`` value differs from its default and from the saved one (the
            experiment keeps its settings).
    """
    from models.errors import InvalidInputError
    from robot.session.settings import flag_name

    for key, given_value in given.items():
        if key in keep:
            continue
        own = saved.get(key, defaults.get(key))
        if given_value != defaults.get(key) and given_value != own:
            raise InvalidInputError(
                f"{flag_name(key)} {given_value} differs from the run's {own!r}; --resume keeps the run's settings "
                f"except {', '.join(flag_name(k) for k in keep)} (start a new run to change the others)")
    return defaults | saved | {key: given[key] for key in keep}


def resume_runs(folder: Path, summary: dict, jobs: int | None = None) -> tuple[Any, list[Run]]:
    """``(task, runs)``: every run of ``summary`` continued from its session folder (``jobs``: the planner's cores).

    Raises:
        SessionError: the summary lists no run, or a session folder is missing or damaged.
    """
    from robot.errors import SessionError
    from robot.session import Session

    if not summary["runs"]:
        raise SessionError("the run folder lists no runs to continue")
    runs = []
    for run in summary["runs"]:
        session = Session.load(Path(folder) / "sessions" / f"{run['strategy']}-seed{run['seed']}")
        learner, rounds = session.resume(jobs=jobs)
        runs.append(Run(run["strategy"], run["seed"], (session, learner), rounds))
    return runs[0].resumed[0].task, runs


def round_result(rec, learner, n_queries: int) -> dict:
    """A round of ``queries.json``, in the task file's units: ``queries``, what is asked of the teacher (the
    strategy's ranked states and scores), and ``planner``, the query planner's own result (its multi-start
    ``candidates``, ``H2(q)``, timings) when the round planned, else ``None``."""
    to_task = learner.world.units.to_task
    sres = learner.strategy_results[-1]
    planner = None
    if rec.q_entropy is not None:  # this round planned
        planner = learner.results[-1].to_dict()
        planner["candidates"] = [q | {"x": to_task(q["x"]).tolist()} for q in planner.pop("queries")[:n_queries]]
    return {"iteration": rec.iteration, "strategy": rec.strategy,
            "queries": [{"x": to_task(x).tolist(), "score": float(v)}
                        for x, v in zip(sres.queries[:n_queries], sres.scores[:n_queries])],
            "planner": planner}


def task_row(rec, units, seed: int) -> dict:
    """A round's ``history.json`` row, its queries in the task file's units."""
    row = rec.to_dict() | {"seed": seed}
    if row["query"] is not None:
        row["query"] = units.to_task(row["query"]).tolist()
    row["queries"] = [units.to_task(q).tolist() for q in row["queries"]]
    return row


def simulate(task, task_spec: str, settings, summary: dict, runs: list[Run], out: Path, *, iterations: int,
             n_queries: int, until: bool = False, jobs: int | None = None, progress: bool = False,
             with_figures: bool = True) -> Outcome:
    """Run (or continue) each of ``runs`` up to ``iterations`` rounds with the simulated teacher.

    Args:
        task: the loaded task; ``task_spec``: as given (a built-in name or a TOML path), copied into each
            new run's session folder.
        settings: the :class:`~robot.session.SessionSettings` of the new runs (each run's strategy and
            seed replace its own); a continued run keeps its session's.
        summary: ``queries.json`` so far (its ``runs`` are appended to); ``out``: the experiment folder.
        n_queries: the queries of each round written to ``queries.json``.
        until: end a run at the first round whose stopping rule holds.
        jobs: the planner's cores (the results do not depend on it).
        with_figures: the task kind's figures and the entropy curves, after a run without error.
    """
    from models.errors import ActiveBGMMError
    from robot.session import Session

    history: list[dict] = []
    outcome = Outcome(summary)
    try:
        for strategy, seed, resumed, old_rounds in runs:
            if resumed is None:
                run_settings = replace(settings, seed=seed, strategy=strategy)
                learner = run_settings.learner(task, jobs=jobs)
                units = learner.world.units
                session = Session.create(out / "sessions" / f"{strategy}-seed{seed}", task_spec,
                                         demonstrations=[units.demonstration_to_task(d) for d in learner.demonstrations],
                                         settings=run_settings)
            else:
                session, learner = resumed
            outcome.learners[(strategy, seed)] = learner
            run = {"strategy": strategy, "seed": seed, "history": [], "rounds": list(old_rounds)}
            for rec in learner.history:
                row = task_row(rec, learner.world.units, seed)
                run["history"].append(row)
                history.append(row)
            summary["runs"].append(run)

            def on_round(rec, run=run, learner=learner, session=session):
                row = task_row(rec, learner.world.units, run["seed"])
                rnd = round_result(rec, learner, n_queries)
                session.record_round(learner, rec, rnd)
                run["history"].append(row)
                history.append(row)
                run["rounds"].append(rnd)
                write_json_atomic(out / "history.json", history)
                write_json_atomic(out / "queries.json", summary)

            learner.run(iterations, on_round=on_round, progress=progress, until=until)
    except ActiveBGMMError as exc:
        outcome.error = f"{exc} (results so far are in {out})"
    write_json_atomic(out / "history.json", history)
    write_json_atomic(out / "queries.json", summary)

    if with_figures and outcome.learners and outcome.error is None:
        try:
            summary["figures"] = [str(p) for p in figures(task, outcome.learners, summary, out)]
            write_json_atomic(out / "queries.json", summary)
        except ActiveBGMMError as exc:
            outcome.figure_error = str(exc)
    return outcome


def figures(task, learners: dict, summary: dict, out: Path) -> list[Path]:
    """The task kind's own figures (:func:`robot.registry.task_figures`), then the entropy curves of a multi-round run."""
    from planner import figures as curves
    from robot.registry import task_figures

    paths = task_figures(task.kind, learners, out)
    if any(len(run["history"]) > 1 for run in summary["runs"]):
        hist: dict[str, list] = {}
        for run in summary["runs"]:
            hist.setdefault(run["strategy"], []).append(run["history"])
        paths.append(curves.entropy_curves(hist, out / "entropy.png"))
    return paths


def rounds_done(folder: Path) -> int:
    """Rounds committed in a session folder, or in the sessions of an experiment folder (``sessions/*/``)."""
    folder = Path(folder)
    manifests = [folder / "manifest.json"] if (folder / "manifest.json").is_file() else \
        sorted(folder.glob("sessions/*/manifest.json"))
    n = 0
    for m in manifests:
        try:
            n += len(json.loads(m.read_text(encoding="utf-8"))["rounds"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return n

"""``run_queries.py session create|next|add|status|export``: the teaching workflow on the command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

__all__ = ["session_main", "session_parser", "print_next", "plan_from_demos"]


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:+.4f}" for v in x) + "]"


#: The :class:`~robot.session.SessionSettings` fields that ``session create`` sets (flags of the same names).
CREATE_SETTINGS = ("seed", "strategy", "n_components", "q_components", "beta", "prune_dof", "stabilizer", "stop_at",
                   "max_reproduction_error", "tolerance", "fit_seeds", "fit_warm")


def session_parser() -> argparse.ArgumentParser:
    from robot.session.lock import DEFAULT_TIMEOUT
    from robot.session.settings import add_settings_arguments

    p = argparse.ArgumentParser(prog="run-queries session",
                                description="Teaching sessions: your demonstrations in, the next query out.")
    sub = p.add_subparsers(dest="command", required=True, metavar="{create,next,add,status,export}")

    lock = argparse.ArgumentParser(add_help=False)
    lock.add_argument("--wait", type=float, default=DEFAULT_TIMEOUT, metavar="SECONDS",
                      help="how long to wait while another command changes the session "
                           f"(default {DEFAULT_TIMEOUT:g})")

    c = sub.add_parser("create", parents=[lock], help="create a session from a task and recorded demonstrations")
    c.add_argument("dir", type=Path, help="the new session folder")
    c.add_argument("--task", required=True, help="built-in task name or TOML path (copied into the session)")
    c.add_argument("--demos", type=Path, nargs="+", required=True, metavar="PATH",
                   help=".npz / .csv demonstration files, or folders of them (read in name order)")
    add_settings_arguments(c, CREATE_SETTINGS)

    n = sub.add_parser("next", parents=[lock], help="plan the next k queries: print them, write JSON and a picture")
    n.add_argument("dir", type=Path)
    n.add_argument("-k", "--k", type=int, default=1, help="queries to return (default 1)")
    n.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the queries to FILE")
    n.add_argument("--no-figure", action="store_true", help="no picture")
    n.add_argument("--jobs", type=int, default=None, help="cores of the planner and of the Panda's model rollouts (the same results, its paths to rounding)")

    a = sub.add_parser("add", parents=[lock], help="add recorded demonstrations (validated, appended, refitted)")
    a.add_argument("dir", type=Path)
    a.add_argument("files", type=Path, nargs="+", metavar="FILE")

    s = sub.add_parser("status", help="rounds, demonstrations, the monitor and the stopping rule's verdict")
    s.add_argument("dir", type=Path)
    s.add_argument("--json", action="store_true", help="print the status as JSON")

    e = sub.add_parser("export", parents=[lock], help="write the policy parameters as JSON")
    e.add_argument("dir", type=Path)
    e.add_argument("--out", type=Path, default=None, help="file to write (default DIR/policy.json)")
    return p


def _verdict(pred, stop: bool, error: float | None, session) -> str:
    """The monitor line: predicted success, the reproduction error (in units of the task's length unit ℓ
    and in the task file's), and the stopping rule's verdict."""
    if pred is None:
        return "monitor: - (not measured yet, or the task has no planning model)"
    settings = session.settings
    fidelity, rule = "", ""
    if error is not None:
        unit = float(getattr(session.task, "length_unit", 1.0))
        fidelity = f", reproduction error {error:.3f}" + (f" x ℓ = {error * unit:.3g}" if unit != 1.0 else "")
        rule = f" and error <= {settings.max_reproduction_error:g}"
    return (f"monitor: predicted success {pred:.2f}{fidelity}; stopping rule (success >= {settings.stop_at:g}"
            f"{rule}): {'stop, the policy is done' if stop else 'continue teaching'}")


def print_next(nxt, session, file=None) -> None:
    """Print a :class:`~robot.session.NextQueries` as the teacher reads it."""
    file = file or sys.stdout
    print(f"round {nxt.round} ({nxt.n_demos} demonstrations, strategy {nxt.strategy}): demonstrate next from", file=file)
    for i, (q, v) in enumerate(zip(nxt.queries, nxt.scores)):
        print(f"{i + 1:>3}  {_fmt(q)}   score {v:.4f}", file=file)
    print(_verdict(nxt.predicted_success, nxt.would_stop, nxt.reproduction_error, session), file=file)
    print(f"written: {session.folder / nxt.file}" + (f", {session.folder / nxt.figure}" if nxt.figure else ""),
          file=file)


def plan_from_demos(folder: Path, task: str, demos: list[Path], settings, k: int, *, figure: bool = True,
                    jobs: int | None = None, as_json: bool = False) -> None:
    """``run_queries.py --demos``: ``folder`` becomes a session of ``task`` fitted on the ``demos`` files with
    ``settings``; print its first ``k`` queries (``as_json``: as JSON)."""
    from robot.session import Session

    session = Session.create(folder, task, demos=demos, settings=settings)
    nxt = session.next_queries(k, figure=figure, jobs=jobs)
    if as_json:
        json.dump(nxt.to_dict() | {"session": str(folder)}, sys.stdout, indent=1)
        print()
        return
    loaded = session.task
    print(f"task {loaded.name} ({loaded.kind}), session in {folder} (continue with: run_queries.py session add {folder} FILE)")
    print_next(nxt, session)


def session_main(argv: list[str], announce: Callable = lambda out: None,
                 interrupted: Callable | None = None) -> int:
    """Run one session subcommand; errors are printed (exit 2), never a traceback."""
    from models.errors import ActiveBGMMError
    from robot.session import Session
    from robot.session.settings import settings_from_args

    args = session_parser().parse_args(argv)
    announce(args.dir)
    try:
        if not 0.0 <= getattr(args, "wait", 0.0) <= 1e6:
            raise ValueError(f"--wait must be in [0, 1e+06] seconds, got {args.wait}")
        if args.command == "create":
            settings = settings_from_args(args, CREATE_SETTINGS)
            s = Session.create(args.dir, args.task, demos=args.demos, settings=settings, lock_timeout=args.wait)
            st = s.status()
            print(f"session {s.folder}: task {st.task} ({st.kind}), {st.demonstrations} demonstrations, "
                  f"strategy {st.strategy}, seed {st.seed}")
            print(f"next: run_queries.py session next {s.folder}")
        elif args.command == "next":
            if args.jobs is not None and not 1 <= args.jobs <= 256:
                raise ValueError(f"--jobs must be in [1, 256], got {args.jobs}")
            s = Session.load(args.dir)
            s.lock_timeout = args.wait
            nxt = s.next_queries(args.k, figure=not args.no_figure, jobs=args.jobs)
            if args.json is not None:
                from robot.session.atomic import write_json_atomic

                try:
                    write_json_atomic(args.json, nxt.to_dict())
                except OSError as exc:
                    raise ValueError(f"--json {args.json}: cannot write ({exc.strerror or exc})") from None
            print_next(nxt, s)
        elif args.command == "add":
            s = Session.load(args.dir)
            s.lock_timeout = args.wait
            r = s.add_files(args.files)
            print(f"added {r.file} ({r.samples} samples from {r.source}); {r.n_demos} demonstrations")
            print(f"refit: {r.n_components} components; "
                  + _verdict(r.predicted_success, r.would_stop, r.reproduction_error, s))
        elif args.command == "status":
            s = Session.load(args.dir)
            st = s.status()
            if args.json:
                json.dump(st.to_dict(), sys.stdout, indent=1)
                print()
            else:
                print(f"session {st.folder}: task {st.task} ({st.kind}), strategy {st.strategy}, seed {st.seed}")
                print(f"rounds {st.rounds}, demonstrations {st.demonstrations}")
                stale = "" if st.monitor_demos in (None, st.demonstrations) else \
                    f" (measured on {st.monitor_demos} demonstrations)"
                print(_verdict(st.predicted_success, st.would_stop, st.reproduction_error, s) + stale)
                for i, q in enumerate(st.last_queries):
                    print(f"last query {i + 1}: {_fmt(q)}")
        else:
            s = Session.load(args.dir)
            s.lock_timeout = args.wait
            path = s.export_policy(args.out)
            print(f"policy of {s.n_demos} demonstrations written to {path}")
    except KeyboardInterrupt:
        if interrupted is None:
            raise
        return interrupted(args.dir)
    except (ActiveBGMMError, ValueError, OSError) as exc:
        print(f"run-queries session {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0

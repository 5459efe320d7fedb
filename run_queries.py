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
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

__all__ = ["main", "make_world", "write_json_atomic"]


def write_json_atomic(path: Path, obj) -> None:
    """Write JSON to ``path`` through a temporary file and ``os.replace`` (never half-written)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(obj, fh, indent=1)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def make_world(task, seed: int):
    """The simulated world of a task kind (:func:`robot.registry.make_world`)."""
    from robot.registry import make_world as registry_make_world

    return registry_make_world(task, seed=seed)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="run-queries",
        description="Active learning of BGMM control policies: plan where the next demonstration should be given.",
    )
    p.add_argument("--task", default="reach2d", help="built-in task name (reach2d, reach2d_corridor, panda) or a TOML path")
    p.add_argument("--n-queries", type=int, default=1, help="queries to return per round (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first repeat (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<task>-<timestamp>)")
    p.add_argument("--iterations", type=int, default=0, help="rounds of query -> demonstration -> refit (default 0: plan only)")
    p.add_argument("--strategy", default=None,
                   help="query strategy, or several separated by commas: paper, random, coverage, rollout_uncertainty; "
                        "'both' = the default and random (default: coverage where the task has a planning model, else paper)")
    p.add_argument("--batch", type=int, default=1, help="demonstrations per round (default 1)")
    p.add_argument("--until", action="store_true",
                   help="end a run early at the first round whose stopping rule holds (predicted success >= --stop-at)")
    p.add_argument("--stop-at", type=float, default=0.95, help="threshold of the stopping rule (default 0.95)")
    p.add_argument("--stabilizer", choices=("auto", "calibrated", "fixed"), default="auto",
                   help="the tracker's covariance: fitted to the demonstrations, the LQR's own, or (auto, default) whichever the planning model predicts to succeed more often")
    p.add_argument("--repeats", type=int, default=1, help="independent seeds per strategy (default 1)")
    p.add_argument("--n-components", type=int, default=None, help="BGMM components (default: per task)")
    p.add_argument("--q-components", type=int, default=None, help="components of q(x) (default: per task)")
    p.add_argument("--beta", type=float, default=1.0, help="weight of the region prior β (default 1)")
    p.add_argument("--prune-dof", type=float, default=0.5,
                   help="drop BGMM components whose Wishart dof grew by less than this over the prior "
                        "(default 0.5; 0 keeps every component: the paper's all-components predictive, math.md §1)")
    p.add_argument("--jobs", type=int, default=None,
                   help="cores for the q fit and the IPOPT starts (default: all available; results do not depend on it)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout instead of tables")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:+.3f}" for v in x) + "]" if x is not None else "-"


def _print_round_table(runs: list[dict], file=None) -> None:
    file = file or sys.stdout
    print(f"{'strategy':<10} {'seed':>4} {'round':>5} {'demos':>5}  {'H2(q)':>7} {'H2 p(x)':>8} {'success':>7} "
          f"{'pred.':>5} {'s':>6}  query", file=file)
    for run in runs:
        for rec in run["history"]:
            print(
                f"{rec['strategy']:<10} {run['seed']:>4} {rec['iteration']:>5} {rec['n_demos']:>5}  "
                f"{rec['q_entropy']:>7.3f} {rec['marginal_entropy']:>8.3f} {rec['success_rate']:>7.2f} "
                f"{'-' if rec.get('predicted_success') is None else format(rec['predicted_success'], '5.2f'):>5} "
                f"{rec['seconds']:>6.2f}  {_fmt(rec['query'])}",
                file=file,
            )


def _strategies(spec: str | None, world) -> tuple[str, ...]:
    """The strategy names of ``--strategy`` (``both``: the default and random), validated (``world``: its class)."""
    from planner.loop import STRATEGY_ALIASES, default_strategy
    from planner.strategies import STRATEGIES

    default = default_strategy(world)
    if spec is None:
        return (default,)
    names = [n.strip() for n in spec.split(",") if n.strip()]
    out: list[str] = []
    for n in names:
        for name in ((default, "random") if n == "both" else (STRATEGY_ALIASES.get(n, n),)):
            if name not in STRATEGIES:
                raise ValueError(f"--strategy: unknown strategy {n!r}; known: {', '.join(sorted(STRATEGIES))}, both")
            if name not in out:
                out.append(name)
    if not out:
        raise ValueError("--strategy needs at least one name")
    return tuple(out)


def _print_queries(result: dict, file=None) -> None:
    file = file or sys.stdout
    if result.get("strategy_queries") and result.get("strategy") != "paper":
        print(f"next queries of strategy {result['strategy']} (score):", file=file)
        for i, q in enumerate(result["strategy_queries"]):
            print(f"{i + 1:>2}  {_fmt(q['x']):<40} {q['score']:>10.4f}", file=file)
        print("the paper's query problem (information density):", file=file)
    print(f"{'#':>2}  {'query x':<40} {'log p̃(x)':>10} {'q comp':>6} {'weight':>6} {'margin':>7}  status", file=file)
    for i, q in enumerate(result["queries"]):
        print(
            f"{i + 1:>2}  {_fmt(q['x']):<40} {q['log_target']:>10.4f} {q['component']:>6} "
            f"{q['component_weight']:>6.3f} {q['margin']:>7.3f}  {q['status']} ({q['iterations']} it)",
            file=file,
        )
    t = result["timings"]
    print(
        f"H2(q) = {result['q_entropy']:.4f}   KL(q||p̃) = {result['q_kl']:.4f}   "
        f"starts {result['n_starts']}, rejected {result['n_failed']}",
        file=file,
    )
    print("timings [s]: " + ", ".join(f"{k} {v:.3f}" for k, v in t.items()), file=file)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from models.errors import ActiveBGMMError
    from robot.tasks import load_task

    try:
        if args.iterations < 0 or args.repeats < 1 or args.n_queries < 1:
            raise ValueError("--iterations must be >= 0, --repeats and --n-queries >= 1")
        if args.jobs is not None and args.jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
        if not args.prune_dof >= 0:
            raise ValueError(f"--prune-dof must be >= 0, got {args.prune_dof}")
        if args.batch < 1:
            raise ValueError(f"--batch must be >= 1, got {args.batch}")
        if not 0.0 < args.stop_at <= 1.0:
            raise ValueError(f"--stop-at must be in (0, 1], got {args.stop_at}")
        task = load_task(args.task)
        from robot.registry import resolve, task_kind

        strategies = _strategies(args.strategy, resolve(task_kind(task.kind).world))
    except (ActiveBGMMError, ValueError) as exc:
        print(f"run-queries: error: {exc}", file=sys.stderr)
        return 2

    out = args.out or Path("runs") / f"{task.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and any(out.iterdir()):
        print(f"run-queries: error: output folder {out} already holds results; choose another --out", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)

    from planner.loop import ActiveLearner

    summary = {
        "task": task.name,
        "kind": task.kind,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "runs": [],
    }
    history: list[dict] = []
    learners = {}
    status = 0
    try:
        for strategy in strategies:
            for r in range(args.repeats):
                seed = args.seed + r
                world = make_world(task, seed)
                learner = ActiveLearner(
                    world,
                    strategy=strategy,
                    seed=seed,
                    n_components=args.n_components,
                    q_components=args.q_components,
                    n_queries=max(args.n_queries, 3),
                    batch=args.batch,
                    stabilizer=args.stabilizer,
                    stop_at=args.stop_at,
                    problem_options={"beta": args.beta},
                    planner_options={"n_jobs": args.jobs},
                    policy_options={"prune_dof": args.prune_dof},
                )
                learners[(strategy, seed)] = learner
                run = {"strategy": strategy, "seed": seed, "history": [], "rounds": []}
                summary["runs"].append(run)

                def on_round(rec, run=run, learner=learner):
                    row = rec.to_dict() | {"seed": run["seed"]}
                    run["history"].append(row)
                    history.append(row)
                    res = learner.results[-1].to_dict()
                    res["queries"] = res["queries"][: args.n_queries]
                    sres = learner.strategy_results[-1]
                    res["strategy_queries"] = [{"x": x.tolist(), "score": float(v)} for x, v in
                                               zip(sres.queries[: args.n_queries], sres.scores[: args.n_queries])]
                    run["rounds"].append({"iteration": rec.iteration, "strategy": rec.strategy} | res)
                    write_json_atomic(out / "history.json", history)
                    write_json_atomic(out / "queries.json", summary)

                learner.run(args.iterations, on_round=on_round, progress=not args.no_progress and not args.json,
                            until=args.until)
    except ActiveBGMMError as exc:
        print(f"run-queries: error: {exc} (results so far are in {out})", file=sys.stderr)
        status = 1

    if not args.no_figures and learners:
        try:
            summary["figures"] = [str(p) for p in _figures(task, learners, summary, out)]
            write_json_atomic(out / "queries.json", summary)
        except ActiveBGMMError as exc:
            print(f"run-queries: warning: figures failed: {exc}", file=sys.stderr)

    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        print()
    else:
        print(f"task {task.name} ({task.kind}), output in {out}")
        first = summary["runs"][0]["rounds"]
        if first:
            print(f"\nqueries of round {len(first) - 1} ({strategies[0]}, seed {args.seed}):")
            _print_queries(first[-1])
        if args.iterations > 0 or len(summary["runs"]) > 1:
            print()
            _print_round_table(summary["runs"])
    return status


def _figures(task, learners: dict, summary: dict, out: Path) -> list[Path]:
    """The task kind's own figures (:func:`robot.registry.task_figures`), then the entropy curves of a multi-round run."""
    from planner import figures
    from robot.registry import task_figures

    paths = task_figures(task.kind, learners, out)
    if any(len(run["history"]) > 1 for run in summary["runs"]):
        hist: dict[str, list] = {}
        for run in summary["runs"]:
            hist.setdefault(run["strategy"], []).append(run["history"])
        paths.append(figures.entropy_curves(hist, out / "entropy.png"))
    return paths


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Learning curves of the query strategies on the 2D layouts, with paired seeds.

Every (layout, strategy, seed) run starts from the task's initial demonstrations,
is evaluated on the same held-out starts (``--held-out`` drawn once per layout
with a fixed seed) and fits its BGMM with random_state = seed, so strategies
differ only in where they ask.

A layout is a built-in task name, a task file, or a generated random layout:
``genN`` (``gen:A-B`` for ``genA .. genB``, ``gen:N`` for ``genN``) is
:func:`robot.point2d.layouts.generate_layout` of seed ``N``, drawn here, deterministically from
the seed alone, by the rules of that module (so layouts never used for choosing defaults
can be run by name).

``--split`` chooses the held-out starts' seed: ``dev`` (``HELD_OUT_SEED``, the starts
defaults are chosen on) or ``test`` (``TEST_SEED``: other draws, disjoint from the dev and
the oracle's validation starts, for reporting). Every row records its ``split``; rows
without one (written before the field) are ``dev``, and ``--resume`` keeps a run only
of the same split. Each round is appended to ``<out>.jsonl`` as it
finishes; the summary goes to ``<out>.json`` and the figure to ``--figure``.

The ``oracle`` row is a reference that *uses the teacher*: each round it
demonstrates from ``--oracle-candidates`` random starts, refits on each, and
keeps the one with the best success on validation starts (drawn with another
seed, disjoint from the held-out ones). No strategy of the tool does this.

On the Panda held-out success is judged by the world's own MuJoCo rollouts from
the task's held-out starts (``[held_out]`` in the task file; ``--held-out`` and
``--evaluator`` then do not apply), and the oracle is not available. Its ``dev`` starts are the
task file's; ``test`` draws as many by the same rule from a seed derived from the file's and
``TEST_SEED`` (``lc_runs.panda_test_seed``).

Held-out success on the 2D layouts is judged by the planning model (``--evaluator model``, the
point dynamics and rectangles in closed form; ``tests/robot/point2d/test_planning_model.py``
pins its agreement with MuJoCo) or by MuJoCo rollouts (``--evaluator mujoco``,
~15x slower). Strategies never see the held-out starts or the evaluator.

``--mismatch`` (2D) gives the simulated world its own ``[simulator]`` dynamics (servo rate,
actuator gain, actuation noise as a fraction of the speed limit): MuJoCo, the teacher and the
model evaluator (:meth:`~robot.point2d.planning_model.PointPlanningModel.of_simulator`, the same
noise per start as MuJoCo) live in it, while the strategies, the monitor and the stabiliser's
choice plan with the nominal planning model (``[dynamics]``, no gain, no noise). Under a
mismatch the evaluator is therefore a different world from the strategies' model whichever
``--evaluator``; without one, ``--evaluator model`` judges by the strategies' own model.

The runs go to ``--backend local`` (``--jobs`` forked processes, the default) or
``--backend ray`` (each run a Ray task: a local Ray started here, or the cluster at
``--address``; ``bench/sweep_backends.py``, ``docs/sweeps.md``). Either way this
process appends every round to ``<out>.jsonl`` as it arrives, so ``--resume``
picks up a sweep killed on one backend on the other; one progress bar counts the
sweep's rounds, and a failed run is reported while the others go on (exit 1).

    python bench/learning_curves.py                               # full: 3 layouts x 10 seeds x 15 rounds
    python bench/learning_curves.py --backend ray --address auto  # the same on a Ray cluster
    python bench/learning_curves.py --seeds 2 --rounds 2 --strategies visits,random     # reduced (CI)
    python bench/learning_curves.py --layouts gen:0-4 --split test                   # generated layouts, test starts
    python bench/learning_curves.py --from a.json b.json --out merged               # one table and figure of several runs
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "bench"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from sweep_backends import BACKENDS, RoundFinished, RunFailed, SweepBackend, make_backend  # noqa: E402
from lc_runs import (HELD_OUT_SEED, LAYOUTS, SPLITS, STRATEGIES, TEST_SEED, VALIDATION_SEED, evaluator,  # noqa: E402,F401
                     expand_layouts, generated_seed, held_out, iter_rounds, load_layout, panda_test_seed, parse_mismatch,
                     parse_spec, read_rows, refit_settings, row_value, run_one)
from lc_summary import figure, first_reaching, paired, splits_of, summarise  # noqa: E402,F401
from provenance import provenance  # noqa: E402

#: The environment of every run's process on any backend (the same as this one's).
WORKER_ENV = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MUJOCO_GL")}


def sweep(backend: SweepBackend, jobs: list[dict], log: Path, rounds: int) -> tuple[list[dict], list[dict]]:
    """Every job's :func:`iter_rounds` on ``backend``; each row is appended to ``log`` as the driver receives it.

    One progress bar counts the finished rounds of the whole sweep (its ETA is the
    sweep's). A run that fails is reported (layout, strategy, seed, error) and the
    others go on; its rows so far stay in ``log`` (``--resume`` runs it again).

    Returns:
        ``(rows, failures)``: the rows of the runs that finished, in job order (the
        same whatever the backend and the order the runs finished), and one dict per
        failed run (``layout``, ``strategy``, ``seed``, ``error``, ``traceback``).
    """
    from tqdm import tqdm

    per_run = rounds + 1
    got: dict[int, list[dict]] = {i: [] for i in range(len(jobs))}
    finished: set[int] = set()
    failures: list[dict] = []
    with open(log, "a") as fh, tqdm(total=len(jobs) * per_run, desc="rounds", unit="round", smoothing=0.1,
                                    file=sys.stderr) as bar:
        for event in backend.run(iter_rounds, jobs):
            if isinstance(event, RoundFinished):
                fh.write(json.dumps(event.row) + "\n")
                fh.flush()
                got[event.index].append(event.row)
                bar.update(1)
            elif isinstance(event, RunFailed):
                job = jobs[event.index]
                failures.append({"layout": job["layout"], "strategy": job["strategy"], "seed": job["seed"],
                                 "error": event.error, "traceback": event.traceback})
                bar.total -= per_run - len(got[event.index])  # the rounds it will not run
                bar.write(f"run failed: {job['layout']} / {job['strategy']} / seed {job['seed']}: {event.error}",
                          file=sys.stderr)
            else:
                finished.add(event.index)
            bar.set_postfix_str(f"runs {len(finished)}/{len(jobs)}" + (f", {len(failures)} failed" if failures else ""))
    return [row for i in sorted(finished) for row in got[i]], failures


def _run_key(row: dict) -> tuple:
    """What makes two runs the same: layout, strategy, seed and the settings that change the rows."""
    stabilizer = row.get("stabilizer", "auto")  # rows before the kind's default were "auto"
    return (row["layout"], row["strategy"], row["seed"], row_value(row, "split"), row.get("evaluator"),
            stabilizer or "default", row.get("n_components"), json.dumps(row.get("mismatch") or None, sort_keys=True),
            row_value(row, "fit_seeds"), bool(row_value(row, "fit_warm")))


def completed_runs(log: Path, rounds: int) -> dict[tuple, list[dict]]:
    """The runs of ``log`` (a ``.jsonl``) with every round ``0..rounds``, by :func:`_run_key`."""
    by: dict[tuple, dict[int, dict]] = {}
    for line in log.read_text().splitlines():
        if line.strip():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
            by.setdefault(_run_key(row), {})[row["round"]] = row
    return {k: [v[i] for i in range(rounds + 1)] for k, v in by.items() if set(v) >= set(range(rounds + 1))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--layouts", default=",".join(LAYOUTS),
                   help="comma-separated task names or files; genN or gen:A-B for generated random layouts")
    p.add_argument("--split", choices=tuple(SPLITS), default="dev",
                   help="the held-out starts: dev (seed HELD_OUT_SEED, for choosing) or test (TEST_SEED, for reporting)")
    p.add_argument("--strategies", default=",".join(STRATEGIES),
                   help="comma-separated; a strategy's options after '@', separated by ';' (coverage@radius=0.2)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0,
                   help="run seeds first-seed .. first-seed + seeds - 1 (split one benchmark over processes or machines)")
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--held-out", type=int, default=100)
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--evaluator", choices=("model", "mujoco"), default="model")
    p.add_argument("--n-components", type=int, default=None, help="BGMM components (default: the task kind's)")
    p.add_argument("--fit-warm", action=argparse.BooleanOptionalAction, default=None,
                   help="each refit also tries a fit warm-started from the last kept one (default: the task kind's; "
                        "rows record the one used)")
    p.add_argument("--fit-seeds", type=int, default=None,
                   help="BGMM initialisations per refit, the monitor's best kept (default: the task kind's; every "
                        "row records the one used)")
    p.add_argument("--stabilizer", default=None, metavar="NAME",
                   help="the tracker's covariance in the executed product of experts (planner.loop.STABILIZERS; "
                        "default: the task kind's, rows say 'default')")
    p.add_argument("--mismatch", default=None, metavar="KEY=VALUE,...",
                   help="a 2D simulated world that differs from the task's nominal dynamics, as [simulator] keys "
                        "(servo_rate=20,actuator_gain=0.7,actuation_noise=0.1): strategies plan with the nominal "
                        "planning model, the teacher and the evaluator live in the mismatched world")
    p.add_argument("--oracle-candidates", type=int, default=10)
    p.add_argument("--monitor-q", action="store_true", help="fit q every round for every strategy (H2(q) in the rows)")
    p.add_argument("--jobs", type=int, default=None,
                   help="runs at once: local processes (default 2), or the CPUs of the local Ray started by "
                        "--backend ray (default: the machine's; not used with --address)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: forked processes of this machine; ray: each run a Ray task (bench/sweep_backends.py)")
    p.add_argument("--address", default=None,
                   help="--backend ray: the cluster to run on ('auto': the one this machine joined with "
                        "'ray start'); default: a local Ray started here")
    p.add_argument("--worker-root", type=Path, default=None,
                   help="--backend ray: this repository's folder on the cluster's machines (default: the same as here)")
    p.add_argument("--planner-jobs", type=int, default=1,
                   help="processes of each run's own planner (planner.parallel); a Ray task declares this many CPUs "
                        "(local: --jobs x --planner-jobs processes in all)")
    p.add_argument("--out", type=Path, default=Path("bench/results/learning_curves"))
    p.add_argument("--figure", type=Path, default=None, help="default: <out>.png")
    p.add_argument("--resume", action="store_true",
                   help="keep the complete runs already in <out>.jsonl (same layout, strategy, seed and settings) "
                        "and run only the others")
    p.add_argument("--from", dest="sources", type=Path, nargs="+", default=None,
                   help="summarise the rows of earlier runs (their .json or .jsonl files) instead of running")
    args = p.parse_args(argv)
    if args.sources:
        rows = []
        for src in args.sources:
            if not src.is_file():
                p.error(f"--from: no such file {src}")
            rows += read_rows(src)
        summary = summarise(rows)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"sources": [str(s) for s in args.sources], "split": splits_of(rows),
                                   "summary": summary, "rows": rows}, indent=1))
        os.replace(tmp, args.out.with_suffix(".json"))
        print("figure:", figure(summary, args.figure or args.out.with_suffix(".png")))
        return 0
    from planner.strategies import STRATEGIES as KNOWN

    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    for s in strategies:
        if parse_spec(s)[0] not in KNOWN and s != "oracle":
            p.error(f"unknown strategy {s!r}; known: {', '.join(sorted(KNOWN))}, oracle")
    if (args.seeds < 1 or args.first_seed < 0 or args.rounds < 0 or args.held_out < 2
            or (args.jobs is not None and args.jobs < 1) or args.planner_jobs < 1
            or (args.fit_seeds is not None and args.fit_seeds < 1)):
        p.error("--seeds, --jobs, --planner-jobs, --fit-seeds >= 1, --first-seed, --rounds >= 0, --held-out >= 2")
    from models.errors import ActiveBGMMError

    root = args.worker_root or ROOT
    try:
        backend = make_backend(args.backend, jobs=args.jobs, address=args.address, cpus_per_run=args.planner_jobs,
                               python_path=(str(root), str(root / "bench")), env=WORKER_ENV)
    except ActiveBGMMError as exc:
        p.error(str(exc))
    mismatch = parse_mismatch(p, args.mismatch)
    try:
        layouts = expand_layouts(args.layouts)
    except ActiveBGMMError as exc:
        p.error(f"--layouts: {exc}")
    # a generated layout is drawn once here and sent to the runs as its table
    tables = {l: load_layout(l).to_dict() for l in layouts if generated_seed(l) is not None}
    refits = {l: refit_settings(load_layout(l, tables.get(l)), args.fit_seeds, args.fit_warm) for l in layouts}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    log = args.out.with_suffix(".jsonl")
    jobs = [dict(layout=l, strategy=s, seed=sd, rounds=args.rounds, held_out=args.held_out, batch=args.batch,
                 evaluator=args.evaluator, stabilizer=args.stabilizer, oracle_candidates=args.oracle_candidates,
                 monitor_q=args.monitor_q, n_components=args.n_components, planner_jobs=args.planner_jobs,
                 **refits[l],
                 mismatch=mismatch, split=args.split, **({"task": tables[l]} if l in tables else {}))
            for l in layouts for sd in range(args.first_seed, args.first_seed + args.seeds)
            for s in strategies]
    rows: list[dict] = []
    if args.resume and log.is_file():
        done = completed_runs(log, args.rounds)
        keep = [j for j in jobs if _run_key(j) in done]
        for j in keep:
            rows += done[_run_key(j)]
        jobs = [j for j in jobs if _run_key(j) not in done]
        print(f"--resume: {len(keep)} complete runs kept from {log}, {len(jobs)} to run", file=sys.stderr)
    tmp_log = log.with_suffix(".jsonl.tmp")
    tmp_log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    os.replace(tmp_log, log)
    with backend:
        t0 = time.perf_counter()
        new_rows, failures = sweep(backend, jobs, log, args.rounds)
        seconds = time.perf_counter() - t0
    rows += new_rows
    print(f"\n{len(jobs)} runs in {seconds:.0f} s ({backend.describe()}, evaluator {args.evaluator})"
          + (f"; {len(failures)} failed" if failures else ""))
    for f in failures:
        print(f"  failed: {f['layout']} / {f['strategy']} / seed {f['seed']}: {f['error']}")
    summary = summarise(rows) if rows else {}
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "split": args.split,
                               **provenance(argv, __file__), "seconds": seconds,
                               "backend": {"name": backend.name, "where": backend.describe(),
                                           "start_seconds": backend.start_seconds},
                               "summary": summary, "rows": rows, "failures": failures}, indent=1))
    os.replace(tmp, args.out.with_suffix(".json"))
    if summary:
        print("figure:", figure(summary, args.figure or args.out.with_suffix(".png")))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

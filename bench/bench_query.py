"""Time one query of the active-learning loop, stage by stage, against simple baselines.

Set-up as in the first round of :class:`planner.loop.ActiveLearner` (no
``problem_options``: the problem's own defaults; ``run_queries.py`` passes
``--beta``, default 1): the task and its world, the demonstrations from ``world.initial_starts()`` (timed separately), then

* policy fit: ``BGMMPolicy(DEFAULTS[kind]["n_components"], random_state=0).fit``;
* target build: ``build_problem`` + ``QueryPlanner(...)`` with the per-task
  defaults (done once per run, reused by every round; reported apart);
* the cold query ``planner.plan()``: its ``q_fit``, ``multistart`` and ``select`` timings;
* a warm query as in round 2: the teacher demonstrates from the query (the
  Panda: the validation), the policy is refit, ``plan(init_q=previous.q, round_index=1)``.

Baselines for the cold query, with the same policy, the same
``target.evaluate`` and the same exact check ``problem.feasibility(x) >= 0``:

* 2D: the best feasible point of a dense grid over the region;
* Panda: the best of N random feasible configurations (``world.random_start``),
  N chosen so that it takes about as long as our query;
* both: scipy L-BFGS-B (finite-difference gradients of ``target.evaluate`` at one
  point, bounds = region) from the same starts as ours (the means of our ``q``
  by decreasing weight, plus the same extra starts); it cannot take the obstacle
  constraints, so its best *feasible* end point counts.

"Ours" in the method table is the planning time (q fit + multistart + select);
every method shares the policy fit and the target build, so they are left out
of the ratios. The stage table's total adds the policy fit.

Run: ``python bench/bench_query.py --task reach2d|panda [--repeats R]``
(times are medians over the repeats; the machine is shared, compare ratios).
``--strategies visits,random`` adds each strategy's own query time on the loop's initial model,
as a ratio to the same learner's warm paper plan (a strategy that runs its own planner, ``planned``,
on a learner of its own: its rollouts, q fit and multistart, the first, cold, round left out).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models import BGMMPolicy  # noqa: E402
from models.errors import ActiveBGMMError  # noqa: E402
from planner.query import QueryPlanner  # noqa: E402
from robot.registry import DEFAULTS, build_problem, planner_defaults  # noqa: E402
from robot.registry import make_world as registry_make_world  # noqa: E402
from robot.tasks import load_task  # noqa: E402
from query_baselines import grid_baseline, lbfgsb_baseline, random_baseline  # noqa: E402

__all__ = ["main"]

SEED = 0
TARGETS = {  # the time budget of one query, per task kind
    "point2d": ("whole query (fit + q fit + multistart + select) under 0.15 s "
                "at a log_target no worse than every baseline", 0.15),
    "panda": ("one query (fit + q fit + multistart + select, without validation) under 1 s, "
              "scoring at least as high as every baseline", 1.0),
}


def make_world(task):
    return registry_make_world(task, seed=SEED)


def fit_policy(policy: BGMMPolicy, demos, world=None) -> float:
    """Seconds of fitting ``policy`` to ``demos`` as the loop does: in the world's policy space
    (its optional ``to_policy_space``, e.g. the Panda's cup-pose features), conversion included."""
    t0 = time.perf_counter()
    convert = getattr(world, "to_policy_space", None)
    demos = [convert(d) for d in demos] if convert is not None else demos
    policy.fit(np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos]))
    return time.perf_counter() - t0


def build_planner(task, world, policy):
    """``(problem, planner, build_problem seconds, construction seconds)`` as the loop builds them."""
    t0 = time.perf_counter()
    problem = build_problem(task, policy, world=world)
    t_problem = time.perf_counter() - t0
    opts = dict(planner_defaults(task.kind), seed=SEED, feasibility=problem.feasibility)
    t0 = time.perf_counter()
    planner = QueryPlanner(problem.terms, problem.constraints, problem.low, problem.high, **opts)
    return problem, planner, t_problem, time.perf_counter() - t0


def plan_seconds(res) -> float:
    return res.timings["q_fit"] + res.timings["multistart"] + res.timings["select"]


def our_starts(planner: QueryPlanner, res, round_index: int = 0) -> np.ndarray:
    """The starts ``plan`` ran IPOPT from: q's means by decreasing weight, then the extra starts."""
    q = res.q
    starts = [q.means[k] for k in np.argsort(-q.weights, kind="stable")]
    if planner.extra_starts:
        rng = np.random.default_rng([planner.seed, round_index])
        starts.extend(rng.uniform(planner.low, planner.high, size=(planner.extra_starts, planner.target.dim)))
    return np.clip(np.array(starts), planner.low, planner.high)


def rejection_summary(problem, res) -> str:
    """Rejected IPOPT runs by reason, with the exact margins of the infeasible end points."""
    statuses = [r["status"] for r in res.rejected if r["reason"].startswith("IPOPT")]
    margins = [problem.feasibility(np.array(r["x"])) for r in res.rejected if r["reason"].startswith("infeasible")]
    parts = [f"{s}: {statuses.count(s)}" for s in sorted(set(statuses))]
    if margins:
        parts.append(f"infeasible: {len(margins)}, exact margins {min(margins):.2g} .. {max(margins):.2g}")
    return "; ".join(parts)


def validate(world, res) -> tuple[object | None, float, list[str]]:
    """Teacher demonstration from the returned queries, then the other candidates, until one succeeds."""
    options = list(res.queries) + [c for c in res.candidates if c not in res.queries]
    notes = []
    for k, qr in enumerate(options):
        t0 = time.perf_counter()
        try:
            demo = world.demonstrate(np.array(qr.x))
        except ActiveBGMMError as exc:
            notes.append(f"query option {k} (log_target {qr.log_target:.3f}) rejected after "
                         f"{time.perf_counter() - t0:.2f} s: {exc}")
            continue
        return demo, time.perf_counter() - t0, notes
    return None, float("nan"), notes


def fcl_seconds(world, rng, n: int) -> float:
    """Median seconds of one ``distances_and_jacobian`` call over ``n`` uniform configurations of the region."""
    out = []
    for q in rng.uniform(world.task.low, world.task.high, (n, 7)):
        t0 = time.perf_counter()
        world.collision.distances_and_jacobian(q)
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def one_repeat(task, world, demos, args) -> dict:
    kind = task.kind
    t: dict[str, float] = {}
    info: dict = {"notes": []}
    policy = BGMMPolicy(DEFAULTS[kind]["n_components"], random_state=SEED)
    t["fit"] = fit_policy(policy, demos, world)
    problem, planner, t["build_problem"], t["planner_wall"] = build_planner(task, world, policy)
    t["build_seconds"] = planner.build_seconds
    t["build"] = t["build_problem"] + t["planner_wall"]

    res = planner.plan(n_queries=3)
    for k in ("q_fit", "multistart", "select"):
        t[k] = res.timings[k]
    t["plan"] = plan_seconds(res)
    t["total"] = t["fit"] + t["plan"]
    info["n_starts"], info["n_failed"] = res.n_starts, res.n_failed
    info["rejected"] = rejection_summary(problem, res)
    p = planner.target.parameters()
    ev = planner.target.evaluate
    methods = [
        {"name": "ours: returned query (paper's rule)", "log_target": float(ev(np.array(res.queries[0].x)[None], p)[0]),
         "x": np.array(res.queries[0].x), "seconds": t["plan"]},
        {"name": f"ours: best of {len(res.candidates)} candidates", "log_target": float(ev(np.array(res.best.x)[None], p)[0]),
         "x": np.array(res.best.x), "seconds": t["plan"]},
    ]
    rng = np.random.default_rng([SEED, 99])
    if kind == "point2d":
        grid = grid_baseline(problem, planner.target, p, args.grid)
        if args.grid_matched is None:  # fixed by the first repeat, so that every repeat runs the same grid
            args.grid_matched = max(2, int(np.sqrt(t["plan"] / (grid["seconds"] / args.grid**2))))
        methods += [grid, grid_baseline(problem, planner.target, p, args.grid_matched)]
        methods[-1]["name"] += " (time-matched)"
    else:
        methods.append(random_baseline(world, problem, planner.target, p, t["plan"], rng))
    methods.append(lbfgsb_baseline(problem, planner.target, p, our_starts(planner, res)))
    info["methods"] = methods

    if kind == "panda":
        t["fcl"] = fcl_seconds(world, rng, args.fcl_configs)
    demo, t["validate"], notes = validate(world, res)
    info["notes"] += notes
    if demo is None:
        info["notes"].append("no candidate could be demonstrated: the warm round refits on the same data")
        new_demos = demos
    else:
        new_demos = demos + [demo]
    t["warm_fit"] = fit_policy(policy, new_demos, world)
    warm = planner.plan(n_queries=3, init_q=res.q, round_index=1)
    for k in ("q_fit", "multistart", "select"):
        t["warm_" + k] = warm.timings[k]
    t["warm_total"] = t["warm_fit"] + plan_seconds(warm)
    info["warm_log_target"] = warm.queries[0].log_target
    info["timings"] = t
    return info


def code_version() -> str:
    """Commit of the checkout and the files changed since (the bench runs whatever is checked out)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    changed = [line[3:] for line in dirty if line.strip()]
    return head + (f" + uncommitted changes to {', '.join(changed)}" if changed else "")


def fmt_row(cells, widths) -> str:
    return "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))


def report(task, args, runs: list[dict], demo_seconds: float, n_demos: int) -> None:
    kind = task.kind
    d = DEFAULTS[kind]
    med = {k: statistics.median(r["timings"][k] for r in runs) for k in runs[0]["timings"]}
    spread = {k: (min(r["timings"][k] for r in runs), max(r["timings"][k] for r in runs)) for k in med}
    first = runs[0]
    print(f"task {task.name} ({kind}): {n_demos} initial demonstrations, BGMM K={d['n_components']}, "
          f"q M={d['q_components']} x {d['n_draws']} draws, qfit max_iter={d['qfit_max_iter']}, "
          f"extra starts {d['extra_starts']}; {len(runs)} repeat(s), medians "
          f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')})")
    print(f"code: {code_version()}")
    print(f"cold query: IPOPT runs {first['n_starts']}, rejected {first['n_failed']}"
          + (f" ({first['rejected']})" if first["rejected"] else ""))
    print()
    rows = [
        ("demonstrations (initial, not in total)", None, demo_seconds),
        ("policy fit", "fit"),
        ("target build: build_problem", "build_problem"),
        ("target build: QueryPlanner(...) wall", "planner_wall"),
        ("  of which QueryPlanner.build_seconds", "build_seconds"),
        ("target build (once per run, not in total)", "build"),
        ("q fit", "q_fit"),
        ("multistart", "multistart"),
        ("select", "select"),
        ("TOTAL query (fit + q fit + multistart + select)", "total"),
    ]
    if kind == "panda":
        rows.append((f"FCL distances_and_jacobian, one call (median of {args.fcl_configs})", "fcl"))
    rows += [
        ("validation: world.demonstrate(query)" if kind == "panda" else "teacher demonstration of the query", "validate"),
        ("warm (round 2): policy refit", "warm_fit"),
        ("warm: q fit (init_q = previous q)", "warm_q_fit"),
        ("warm: multistart", "warm_multistart"),
        ("warm: select", "warm_select"),
        ("warm TOTAL (refit + q fit + multistart + select)", "warm_total"),
    ]
    w = (50, 10, 20)
    print(fmt_row(("stage", "seconds", "min .. max"), w))
    print("-" * (sum(w) + 4))
    for row in rows:
        if row[1] is None:
            print(fmt_row((row[0], f"{row[2]:.4f}", "(once)"), w))
            continue
        k = row[1]
        lo, hi = spread[k]
        print(fmt_row((row[0], f"{med[k]:.4f}", f"{lo:.4f} .. {hi:.4f}"), w))
    print()

    ours = med["plan"]
    w = (58, 12, 9, 9)
    print(fmt_row(("method (cold query, same policy and target)", "log_target", "seconds", "ratio"), w))
    print("-" * (sum(w) + 6))
    for m_idx, m in enumerate(first["methods"]):
        secs = statistics.median(r["methods"][m_idx]["seconds"] for r in runs)
        print(fmt_row((m["name"], f"{m['log_target']:.6f}", f"{secs:.4f}", f"{secs / ours:.2f}"), w))
    print("(seconds of ours = q fit + multistart + select; ratio = seconds / ours; "
          "the L-BFGS-B starts come from our q fit)")
    values = [[m["log_target"] for m in r["methods"]] for r in runs]
    if any(not np.allclose(v, values[0]) for v in values):
        print("note: log_targets differ between repeats:", values)
    print(f"warm query log_target (refitted policy, not comparable): {first['warm_log_target']:.4f}")
    for note in first["notes"]:
        print("note:", note)
    print()

    text, limit = TARGETS[kind]
    baselines = [m["log_target"] for m in first["methods"][2:]]
    print(f"target: {text}")
    for m in first["methods"][:2]:
        fast = med["total"] < limit
        good = all(m["log_target"] >= b - 1e-6 for b in baselines)
        print(f"  {m['name']}: total {med['total']:.3f} s {'<' if fast else '>='} {limit:g} s; "
              f"log_target {m['log_target']:.6f} vs baselines {', '.join(f'{b:.6f}' for b in baselines)} "
              f"-> {'MET' if fast and good else 'NOT MET'}")
    if kind == "panda":
        print(f"  (target build {med['build']:.2f} s once per run, validation {med['validate']:.2f} s not included)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=("reach2d", "panda"), default="reach2d")
    ap.add_argument("--repeats", type=int, default=None, help="default 3 for reach2d, 1 for panda")
    ap.add_argument("--grid", type=int, default=400, help="2D grid points per axis (default 400)")
    ap.add_argument("--grid-matched", type=int, default=None,
                    help="points per axis of the time-matched 2D grid (default: from the first repeat's timing)")
    ap.add_argument("--fcl-configs", type=int, default=200, help="configurations for the FCL timing")
    ap.add_argument("--strategies", default="",
                    help="also time these strategies' queries (comma-separated, e.g. visits,random) on the initial "
                         "model against the loop's warm paper plan (q fit + multi-start), medians of --repeats")
    ap.add_argument("--strategy-jobs", default="1",
                    help="the learner's n_jobs for --strategies, comma-separated: one table each (default 1)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.task == "reach2d" else 1)

    task = load_task(args.task)
    world = make_world(task)
    t0 = time.perf_counter()
    demos = [world.demonstrate(s) for s in world.initial_starts()]
    demo_seconds = time.perf_counter() - t0
    runs = [one_repeat(task, world, demos, args) for _ in range(repeats)]
    report(task, args, runs, demo_seconds, len(demos))
    if args.strategies:
        whole = {k: statistics.median(r["timings"][k] for r in runs) for k in ("warm_fit", "warm_total")}
        for jobs in (int(j) for j in args.strategy_jobs.split(",") if j.strip()):
            strategy_table(world, [n.strip() for n in args.strategies.split(",") if n.strip()], max(repeats, 3), jobs,
                           whole)
    return 0


def strategy_table(world, names: list[str], repeats: int, jobs: int = 1, whole: dict | None = None) -> None:
    """Median seconds of each strategy's ``query`` (k = 1) on the loop's initial model, against the warm
    paper plan of the same learner (the plan of the first round is the cold one and is left out), both
    with the learner's ``n_jobs = jobs`` (the multistart's processes; the planning model's rollouts).

    With ``whole`` (the stage table's medians ``warm_fit`` and ``warm_total``) also the whole query of a
    round: the strategy's query plus the policy refit, against the paper's whole warm query
    (refit + q fit + multistart + select) of round 2."""
    from planner.loop import ActiveLearner, kind_strategy_options
    from planner.strategies import make_strategy

    learner = ActiveLearner(world, strategy="paper", seed=0, monitor_q=False, planner_options={"n_jobs": jobs})
    learner.plan()  # cold: builds and warms the q fit
    plan = []
    for _ in range(repeats):
        t = time.perf_counter()
        learner.plan()
        plan.append(time.perf_counter() - t)
    base = float(np.median(plan))
    extra = (f" whole query: + refit {whole['warm_fit']:.3f} s, × paper's whole warm query ({whole['warm_total']:.3f} s) |"
             if whole else "")
    print(f"\n| strategy query (initial model, k = 1, n_jobs = {jobs}) | median s | range | × warm paper plan "
          f"({base:.3f} s) |" + extra)
    print("|---|---|---|---|" + ("---|" if whole else ""))
    for name in names:
        strategy, times = make_strategy(name, **kind_strategy_options(world, name)), []
        if strategy.needs_planner:  # it runs its own planner: a learner of its own, its cold first round left out
            own = ActiveLearner(world, strategy=name, seed=0, monitor_q=False, planner_options={"n_jobs": jobs})
            own.propose(1)
        for _ in range(repeats):
            if strategy.needs_planner:  # its rollouts, q fit and multistart
                t = time.perf_counter()
                own.propose(1)
            else:
                context = learner.context(learner.results[-1])
                t = time.perf_counter()
                strategy.query(context, k=1)
            times.append(time.perf_counter() - t)
        med = float(np.median(times))
        cell = f" {(med + whole['warm_fit']) / whole['warm_total']:.2f} |" if whole else ""
        print(f"| {name} | {med:.3f} | {min(times):.3f}–{max(times):.3f} | {med / base:.2f} |" + cell)


if __name__ == "__main__":
    raise SystemExit(main())

"""One round of the active-learning loop, stage by stage, for several settings of the same learner.

A round as the Panda issue counts it: the query (the loop's monitor and the strategy's query), its
validation by a simulated demonstration (the teacher), and the refit (BGMM, the planning model's
calibration, the tracker, and ``auto``'s choice where it is the stabilizer). The held-out evaluation
is timed beside it (``--evaluate``) but is the benchmark's, not the round's.

Every setting runs the same learner (same seed, the same initial demonstrations: the teacher
demonstrates once and every setting starts from a copy) for ``--rounds`` rounds, and the queries of
every setting are compared with the first one's: settings that only change where the work runs
(``jobs``) must ask the same queries. The first setting is the baseline of the ratio column.

Printed: per setting and stage, the median wall seconds over the rounds (range in brackets), the CPU
seconds of this process (forked workers' time is not in it), the round's median, its ratio to the
baseline, and whether it is under ``--target``.

Run: ``python bench/bench_round.py [--layout panda_box] [--strategy visits] [--rounds 3]
[--settings "jobs=1;stabilizer=auto" "jobs=1" "jobs=2" "jobs=1;fit_seeds=3;fit_warm=false"] [--evaluate]``. A
setting that changes the learner (``stabilizer``, ``fit_seeds``, ``fit_warm``) may ask other queries ("same queries" says so).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from threadpoolctl import threadpool_limits  # noqa: E402

from planner.loop import ActiveLearner  # noqa: E402
from robot.registry import make_world  # noqa: E402
from robot.tasks import load_task  # noqa: E402

STAGES = ("monitor", "strategy", "teacher", "refit")


def parse_setting(text: str) -> dict:
    """``"jobs=2;stabilizer=auto;fit_seeds=3;fit_warm=false"`` -> ``{"jobs": 2, "stabilizer": "auto",
    "fit_seeds": 3, "fit_warm": False}`` (``jobs`` default 1; the others default to the task kind's)."""
    out: dict = {"jobs": 1, "stabilizer": None, "fit_seeds": None, "fit_warm": None}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        key, _, value = part.partition("=")
        if key in ("jobs", "fit_seeds"):
            if not value.isdigit() or int(value) < 1:
                raise SystemExit(f"setting {key!r} in {text!r} must be an integer >= 1, got {value!r}")
            out[key] = int(value)
        elif key == "stabilizer":
            out["stabilizer"] = value
        elif key == "fit_warm":
            if value.lower() not in ("true", "false"):
                raise SystemExit(f"setting 'fit_warm' in {text!r} must be true or false, got {value!r}")
            out["fit_warm"] = value.lower() == "true"
        else:
            raise SystemExit(f"unknown setting {key!r} in {text!r} (known: jobs, stabilizer, fit_seeds, fit_warm)")
    return out


def timed(clock: dict, name: str, fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    clock.setdefault(name, []).append((time.perf_counter() - w, time.process_time() - c))
    return out


def run_setting(world, setting: dict, demonstrations: list, rounds: int, strategy: str, evaluate: bool) -> dict:
    """Stage times and queries of ``rounds`` rounds of a fresh learner with ``setting``."""
    learner = ActiveLearner(world, strategy=strategy, seed=0, monitor_q=False, stabilizer=setting["stabilizer"],
                            fit_seeds=setting["fit_seeds"], fit_warm=setting["fit_warm"],
                            demonstrations=list(demonstrations),
                            planner_options={"n_jobs": setting["jobs"]})
    clock: dict = {}
    queries = []
    for _ in range(rounds):
        if evaluate:
            timed(clock, "held-out", lambda: learner.evaluate(learner.poe))
        timed(clock, "monitor", learner.observe_monitor)
        if learner.strategy.needs_planner:  # its rollouts, q fit and multistart
            sres = timed(clock, "strategy", lambda: learner.propose(learner.batch)[1])
        else:
            res = learner.plan() if learner.strategy.needs_result else None
            sres = timed(clock, "strategy", lambda: learner.strategy.query(learner.context(res), k=learner.batch))
        served = timed(clock, "teacher", lambda: learner._demonstrate(sres.queries, [], keep=True))
        timed(clock, "refit", learner._fit)
        queries.append(np.asarray(served[0]) if served else None)
    return {"clock": clock, "queries": queries, "stabilizer": learner.stabilizer}


def _cell(values) -> str:
    v = np.asarray(values)
    return f"{np.median(v):.2f} ({v.min():.2f}–{v.max():.2f})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", default="panda_box")
    p.add_argument("--strategy", default="visits")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--settings", nargs="+", default=["jobs=1;stabilizer=auto", "jobs=1", "jobs=2"])
    p.add_argument("--target", type=float, default=10.0, help="seconds per round (the Panda issue's target)")
    p.add_argument("--evaluate", action="store_true", help="time the held-out evaluation too (not in the round)")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error("--rounds >= 1")
    settings = [parse_setting(s) for s in args.settings]
    threadpool_limits(1)  # one BLAS thread: the jobs setting decides the cores
    world = make_world(load_task(args.layout), seed=0)
    t = time.perf_counter()
    demonstrations = [world.demonstrate(s) for s in world.initial_starts()]
    print(f"{args.layout}, {args.strategy}: {len(demonstrations)} initial demonstrations in "
          f"{time.perf_counter() - t:.1f} s; {args.rounds} rounds per setting; load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    results = []
    for text, setting in zip(args.settings, settings):
        results.append(run_setting(world, setting, demonstrations, args.rounds, args.strategy, args.evaluate))
        print(f"  {text}: done (stabilizer {results[-1]['stabilizer']})", flush=True)
    stages = STAGES + (("held-out",) if args.evaluate else ())
    print("\n| setting | " + " | ".join(f"{s} s" for s in stages) + " | round s (wall) | round CPU s | × baseline "
          f"| < {args.target:g} s | same queries |")
    print("|" + "---|" * (len(stages) + 6))
    base = None
    for text, res in zip(args.settings, results):
        clock = res["clock"]
        wall = np.sum([[w for w, _ in clock[s]] for s in STAGES], axis=0)
        cpu = np.sum([[c for _, c in clock[s]] for s in STAGES], axis=0)
        base = np.median(wall) if base is None else base
        same = all((a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
                   for a, b in zip(res["queries"], results[0]["queries"]))
        cells = [_cell([w for w, _ in clock[s]]) for s in stages]
        print(f"| {text} | " + " | ".join(cells) + f" | {_cell(wall)} | {np.median(cpu):.2f} | "
              f"{np.median(wall) / base:.2f} | {'yes' if np.median(wall) < args.target else 'no'} | "
              f"{'yes' if same else 'NO'} |")
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

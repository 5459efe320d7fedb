#!/usr/bin/env python
"""Two refit rules on the same demonstrations: a recorded learning curve's queries replayed.

For one (strategy, seed) run of a ``bench/learning_curves.py`` log, the task's teacher demonstrates
again from the run's served query of every round, and after each new demonstration the loop refits
in two ways on the same data: fresh fits only (the run's ``fit_seeds`` fresh initialisations, the
monitor's best kept: :func:`planner.refit.refit`, ``fit_warm`` off whatever the task kind's default) and
the same plus a candidate warm-started from the last fit kept by this second rule (``fit_warm``). Both are judged on the run's held-out starts. Since the
data are the same, the difference is the refit rule's alone (the queries a strategy would ask after
the other rule's fits are not replayed: that is a learning curve with ``--fit-warm``).

The teacher's random state follows the replay, not the run: after a query the run's teacher
rejected, the replayed demonstrations may differ (a row's ``recorded`` is the run's success, for
comparison), and a query the replayed teacher cannot serve is skipped (``skipped`` in the row).

    python bench/refit_replay.py RUN.jsonl --strategy visits --seed 1 --out replay.jsonl
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", type=Path, help="a learning-curve .jsonl (or .json) with the run's rows")
    p.add_argument("--strategy", required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", type=Path, required=True, help="rows appended as JSON lines")
    args = p.parse_args(argv)
    from threadpoolctl import threadpool_limits

    from lc_runs import load_layout, read_rows, row_value
    from models.errors import ActiveBGMMError
    from planner.loop import ActiveLearner
    from robot.registry import make_world

    threadpool_limits(1)
    if not args.log.is_file():
        p.error(f"no such file {args.log}")
    rows = read_rows(args.log)
    run = sorted((r for r in rows if r["strategy"] == args.strategy and r["seed"] == args.seed), key=lambda r: r["round"])
    if not run or row_value(run[0], "split") != "dev" or run[0].get("mismatch"):
        p.error(f"{args.log}: no dev-split run of {args.strategy!r} with seed {args.seed}")
    world = make_world(load_layout(run[0]["layout"]), seed=args.seed)
    starts = np.asarray(world.held_out_starts())
    fit_seeds = row_value(run[0], "fit_seeds")
    fresh = ActiveLearner(world, strategy="random", seed=args.seed, fit_seeds=fit_seeds, fit_warm=False)
    warm = ActiveLearner(world, strategy="random", seed=args.seed, fit_seeds=fit_seeds, fit_warm=True,
                         demonstrations=list(fresh.demonstrations))
    recorded = {r["round"]: r["success"] for r in run}
    with args.out.open("a") as out:
        for r in run[:-1]:
            t0 = time.perf_counter()
            row = {"layout": run[0]["layout"], "strategy": args.strategy, "seed": args.seed, "round": r["round"] + 1,
                   "recorded": recorded.get(r["round"] + 1)}
            try:
                demo = world.demonstrate(np.asarray(r["queries"][0], dtype=float))
            except ActiveBGMMError as exc:
                row["skipped"] = str(exc)
            else:
                for name, learner in (("fresh", fresh), ("warm", warm)):
                    learner.demonstrations.append(demo)
                    learner._fit()
                    row[f"{name}_monitor"] = learner.predicted_success()
                    row[f"{name}_success"] = world.success_rate(learner.poe, starts)
                row["warm_kept"] = bool(warm.policy.bgmm_.warm_start)
            row["seconds"] = time.perf_counter() - t0
            print(json.dumps(row), flush=True)
            out.write(json.dumps(row) + "\n")
            out.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

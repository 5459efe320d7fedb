#!/usr/bin/env python
"""Why the Panda's initial task-space model fails: per failing held-out start, the contact, where, and the clearance.

Fits the BGMM on the task's initial demonstrations (task space), rolls the product of experts
with the LQR tracker out in MuJoCo from the held-out starts, and for every failed rollout
records MuJoCo's contact pair, the time of failure, the cup's distance to the target then,
and the FCL clearance profile of the visited configurations (the smallest signed distance per
step, with its pair). Prints a table of failure modes and writes the rows as JSON:

    python bench/panda_failures.py --seed 0 --out /tmp/failures.json

``--replay RUN.jsonl --strategy S --seed N [--rounds R]`` analyses a learning curve's model instead: the
teacher demonstrates again from the served queries of that run's first ``R`` rounds (a query it cannot
serve is skipped), and the executed policy is the loop's own (:class:`planner.loop.ActiveLearner` with the
kind's defaults and the run's ``fit_seeds`` and ``fit_warm``) fitted on the initial and the replayed
demonstrations (with ``fit_warm``, refitted round by round as the run was).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _link(name: str) -> str:
    """A MuJoCo geom name shortened to its body (``panda_link5_c2`` -> ``link5``)."""
    for key in ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "finger", "cup"):
        if key in name:
            return key
    return name


def add_random_demonstrations(world, demos: list, count: int, rng: np.random.Generator) -> list:
    """``demos`` and then the teacher's demonstrations from random region starts until there are ``count``
    (a start the teacher fails from is skipped)."""
    from models.errors import ActiveBGMMError

    demos = list(demos)
    while len(demos) < count:
        try:
            demos.append(world.demonstrate(world.random_start(rng)))
        except ActiveBGMMError:
            continue
    return demos


def _replayed_run(parser, args) -> list[dict]:
    """The rows of the run to replay, by round (the parser's error when the log has none)."""
    sys.path.insert(0, str(ROOT / "bench"))
    from lc_runs import read_rows

    if not args.replay.is_file():
        parser.error(f"no such file {args.replay}")
    run = sorted((r for r in read_rows(args.replay) if r["strategy"] == args.strategy and r["seed"] == args.seed
                  and r["layout"] == args.task), key=lambda r: r["round"])
    if not run:
        parser.error(f"{args.replay}: no run of {args.strategy!r} with seed {args.seed} on {args.task}")
    return run


def _replayed_policy(run: list[dict], args, world, initial: list):
    """The loop's executed policy after replaying the run's served queries (the module docstring);
    ``initial``: the teacher's demonstrations from the task's initial starts, as the loop takes them."""
    from lc_runs import row_value
    from models.errors import ActiveBGMMError
    from planner.loop import ActiveLearner

    rounds = len(run) - 1 if args.rounds is None else args.rounds  # the last row's queries were not demonstrated
    per_round = []
    for r in run[:rounds]:
        per_round.append([])
        for q in r["queries"]:
            try:
                per_round[-1].append(world.demonstrate(np.asarray(q, dtype=float)))
            except ActiveBGMMError as exc:
                print(f"round {r['round']}: query skipped ({exc})")
    # with warm-started refits each fit depends on the one before: refit round by round, as the loop did
    warm = bool(row_value(run[0], "fit_warm"))
    demos = list(initial) + ([] if warm else [d for ds in per_round for d in ds])
    learner = ActiveLearner(world, strategy="random", seed=args.seed, fit_seeds=row_value(run[0], "fit_seeds"),
                            fit_warm=warm, demonstrations=demos)
    for ds in per_round if warm else []:
        if ds:
            learner.add_demonstrations(ds)
    demos = learner.demonstrations
    print(f"replayed {len(demos)} demonstrations; the run's held-out success at round {rounds}: "
          f"{next((r['success'] for r in run if r['round'] == rounds), None)}")
    return learner.poe


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="panda_box")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-components", type=int, default=20)
    p.add_argument("--out", default=None)
    p.add_argument("--random-demos", type=int, default=0,
                   help="add this many teacher demonstrations from random region starts (generator seeded with --seed)")
    p.add_argument("--stabilizer", choices=("fixed", "calibrated"), default="fixed")
    p.add_argument("--no-barrier", action="store_true", help="execute without the clearance barrier")
    p.add_argument("--barrier", default="", help="ClearanceBarrier.for_task options, e.g. reach=0.04,rate=0.2")
    p.add_argument("--replay", type=Path, default=None, help="a learning-curve log whose run (--strategy, --seed) to replay")
    p.add_argument("--strategy", default="visits", help="with --replay: the run's strategy")
    p.add_argument("--rounds", type=int, default=None, help="with --replay: replay this many rounds (default: the run's)")
    args = p.parse_args(argv)
    if args.replay is not None and args.random_demos:
        p.error("--random-demos and --replay: the replay's demonstrations are the run's")
    run = None if args.replay is None else _replayed_run(p, args)
    from models import BGMMPolicy, ProductOfExperts
    from planner.loop import kind_tracker
    from robot.panda.clearance_barrier import ClearanceBarrier
    from robot.registry import make_world
    from robot.tasks import load_task

    task = load_task(args.task)
    world = make_world(task, seed=0)
    options = {k: float(v) for k, v in (kv.split("=") for kv in args.barrier.split(",") if kv)}
    world.barrier = None if args.no_barrier else ClearanceBarrier.for_task(task, world.collision, **options)
    held = world.held_out_starts()
    initial = [world.demonstrate(q) for q in world.initial_starts()]
    if args.replay is not None:
        policy = _replayed_policy(run, args, world, initial)
    else:
        demos = [world.to_policy_space(d) for d in add_random_demonstrations(
            world, initial, len(initial) + args.random_demos, np.random.default_rng(args.seed))]
        S, A = np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
        tracker = world.stabilizer()
        if args.stabilizer == "calibrated":
            tracker = kind_tracker(tracker, world.defaults).fit(S, A)
        policy = ProductOfExperts(BGMMPolicy(args.n_components, random_state=args.seed).fit(S, A), tracker)
    cw = world.collision
    margin = task.tolerances.collision_margin
    rows = []
    for i, q0 in enumerate(held):
        out = world.rollout(policy, q0)
        Q = out.states
        D = np.array([cw.distances(q) for q in Q])  # (T+1, pairs)
        k = D.argmin(axis=1)
        cup_err = np.linalg.norm(world.features(Q)[:, :3] - task.target.position, axis=1)
        below = np.flatnonzero(D.min(axis=1) < margin)
        first = int(below[0]) if len(below) else None
        row = {
            "start": i, "reason": out.reason, "success": bool(out.success), "time": out.info["time"],
            "final_cup_error": out.info["final_cup_error"], "start_cup_error": float(cup_err[0]),
            "start_phi": world.features(Q[:1])[0].tolist(),
            "contacts": out.info["contacts"],
            "contact_bodies": sorted({f"{_link(a)}|{_link(b)}" for a, b in out.info["contacts"]}),
            "min_clearance": float(D.min()),
            "min_pair": list(cw.pairs[int(k[D.min(axis=1).argmin()])]),
            "min_time": float(D.min(axis=1).argmin() * task.dt),
            "first_below_margin": None if first is None else {
                "time": first * task.dt, "cup_error": float(cup_err[first]), "pair": list(cw.pairs[int(k[first])]),
                "d": float(D[first].min())},
            "clearance_profile": D.min(axis=1).round(4).tolist(),
            "closest_pair_profile": [" / ".join(cw.pairs[int(j)]) for j in k],
            "cup_error_profile": cup_err.round(4).tolist(),
            "cup_z_final": float(world.features(Q[-1:])[0, 2]),
        }
        rows.append(row)
        print(f"{i:2d} {out.reason or 'success':9s} t={row['time']:.2f} err={row['final_cup_error']:.3f} "
              f"z={row['cup_z_final']:.3f} contacts={row['contact_bodies']} minFCL={row['min_clearance']:.4f} "
              f"{row['min_pair']}", flush=True)
    n = len(rows)
    print(f"\nheld-out success {np.mean([r['success'] for r in rows]):.2f} ({n} starts)")
    print("reasons:", dict(Counter(r["reason"] or "success" for r in rows)))
    print("contact bodies:", dict(Counter(c for r in rows for c in r["contact_bodies"])))
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

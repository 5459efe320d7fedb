#!/usr/bin/env python
"""Held-out success of the Panda's task-space policy after random region-of-interest demonstrations.

The loop's default strategy on the Panda is ``random``; this measures what it reaches without the
loop's per-round overhead: from the task's initial demonstrations, add teacher demonstrations from
random region starts (a generator seeded with ``seed``; a start the teacher fails from is skipped)
and, at each requested count, fit the BGMM (``random_state = seed``) and roll the product of experts
out in MuJoCo from the held-out starts, with the calibrated and the fixed tracker; ``auto`` is the
one the planning model predicts to succeed from more of 40 region starts (the loop's rule):

    python bench/panda_random_demos.py --seeds 0 1 2 --counts 11 26
    python bench/panda_random_demos.py --no-barrier --seeds 0
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="panda_box")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--counts", type=int, nargs="+", default=[11, 26])
    p.add_argument("--n-components", type=int, default=None, help="default: the kind's")
    p.add_argument("--trackers", default="calibrated,fixed")
    p.add_argument("--no-barrier", action="store_true")
    args = p.parse_args(argv)
    from models import BGMMPolicy, ProductOfExperts
    from panda_failures import add_random_demonstrations
    from planner.kinds import auto_stabilizer, stabilizer_candidates
    from robot.registry import make_world
    from robot.tasks import load_task

    task = load_task(args.task)
    world = make_world(task, seed=0)
    if args.no_barrier:
        world.barrier = None
    held = world.held_out_starts()
    monitor_rng = np.random.default_rng(12345)
    monitor = np.array([world.random_start(monitor_rng) for _ in range(40)])
    initial = [world.demonstrate(q) for q in world.initial_starts()]
    k = world.defaults["n_components"] if args.n_components is None else args.n_components
    print(f"barrier {'off' if world.barrier is None else 'on'}, {k} components, {len(held)} held-out starts")
    print("| seed | demos | tracker | held-out success | failures | auto picks | seconds |")
    print("|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        demos = list(initial)
        for count in sorted(args.counts):
            demos = add_random_demonstrations(world, demos, count, rng)
            t0 = time.perf_counter()
            data = [world.to_policy_space(d) for d in demos[:count]]
            S, A = np.concatenate([d.states for d in data]), np.concatenate([d.actions for d in data])
            bgmm = BGMMPolicy(k, random_state=seed).fit(S, A)
            trackers = stabilizer_candidates(world.stabilizer(), world.defaults, S, A, bgmm)
            model = world.planning_model()
            auto, predicted, _ = auto_stabilizer(bgmm, trackers, lambda poe: float(np.mean(model.simulate(poe, monitor).success)),
                                                 n_starts=len(monitor))
            for name in args.trackers.split(","):
                outs = [world.rollout(ProductOfExperts(bgmm, trackers[name]), q) for q in held]
                reasons = Counter(o.reason for o in outs if o.reason)
                print(f"| {seed} | {count} | {name} | {np.mean([o.success for o in outs]):.2f} | "
                      f"{', '.join(f'{r} {n}' for r, n in reasons.most_common())} | {auto} "
                      f"(predicted {', '.join(f'{n} {v:.2f}' for n, v in predicted.items())}) | "
                      f"{time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Held-out success of the Panda's initial model in each policy space (no queries, no refits).

Fits the BGMM on the task's initial demonstrations (in the policy space under test),
rolls the product of experts with the LQR tracker out in MuJoCo from the task's
held-out starts, and prints success and failure reasons per BGMM seed:

    python bench/panda_initial.py                          # panda_box, both spaces, seeds 0 1 2
    python bench/panda_initial.py --task my_panda.toml --spaces task --seeds 0
    python bench/panda_initial.py --spaces task --stabilizer calibrated --no-barrier
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import copy  # noqa: E402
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
    p.add_argument("--spaces", default="task,joint")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--n-components", type=int, default=20)
    p.add_argument("--stabilizer", choices=("fixed", "calibrated"), default="fixed",
                   help="the LQR's own covariance, or fitted to the demonstrations' residuals")
    p.add_argument("--no-barrier", action="store_true", help="execute without the clearance barrier")
    args = p.parse_args(argv)
    from models import BGMMPolicy, ProductOfExperts
    from planner.loop import kind_tracker
    from robot.registry import make_world
    from robot.tasks import load_task
    from robot.tasks.loader import task_from_dict

    base = load_task(args.task)
    print("| policy space | BGMM seed | held-out success | failures | seconds |")
    print("|---|---|---|---|---|")
    for space in args.spaces.split(","):
        data = copy.deepcopy(base.to_dict())
        data["policy"] = {"space": space}
        task = task_from_dict(data, f"{base.source} (policy space {space})")
        world = make_world(task, seed=0)
        if args.no_barrier:
            world.barrier = None
        held = world.held_out_starts()
        demos = [world.to_policy_space(world.demonstrate(q)) for q in world.initial_starts()]
        S, A = np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
        for seed in args.seeds:
            t0 = time.perf_counter()
            policy = BGMMPolicy(args.n_components, random_state=seed).fit(S, A)
            tracker = world.stabilizer()
            if args.stabilizer == "calibrated":
                tracker = kind_tracker(tracker, world.defaults).fit(S, A)
            outs = [world.rollout(ProductOfExperts(policy, tracker), q) for q in held]
            reasons = Counter(o.reason for o in outs if o.reason)
            print(f"| {space} | {seed} | {np.mean([o.success for o in outs]):.2f} ({len(held)} starts) | "
                  f"{', '.join(f'{k} {v}' for k, v in reasons.most_common())} | {time.perf_counter() - t0:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

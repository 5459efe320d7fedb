#!/usr/bin/env python
"""Round 0 of a Panda learning curve: the held-out success of the learner fitted on the initial demonstrations.

As ``bench/learning_curves.py`` measures round 0: an :class:`planner.loop.ActiveLearner` (the kind's
defaults, seeded with the BGMM seed) fitted on the task's initial demonstrations, its product of experts
rolled out in MuJoCo from the task's held-out starts (:meth:`robot.panda.world.PandaWorld.success_rate`).
With ``--teachable`` it also prints the teacher's success fraction over region draws
(:func:`robot.panda.teachable.teachability`) against the required one:

    python bench/panda_round0.py --task panda_wide --seeds 0 1
    python bench/panda_round0.py --task panda_wide --seeds 0 --teachable
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

for _var, _value in (("OPENBLAS_NUM_THREADS", "1"), ("MUJOCO_GL", "egl")):
    os.environ.setdefault(_var, _value)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="panda_wide")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--teachable", action="store_true", help="also measure the region's teachable fraction")
    args = p.parse_args(argv)
    import time
    from collections import Counter

    import numpy as np
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from planner.loop import ActiveLearner
    from robot.panda.rollout import rollouts
    from robot.panda.teachable import TEACHABLE_FRACTION, teachability
    from robot.registry import make_world
    from robot.tasks import load_task

    task = load_task(args.task)
    if args.teachable:
        r = teachability(task)
        print(f"{args.task}: teacher successes {r.successes}/{r.draws} region draws = {r.fraction:.2f} "
              f"(required {TEACHABLE_FRACTION:.2f}); failures {r.reasons or 'none'}; {r.seconds:.0f} s", flush=True)
    world = make_world(task, seed=0)
    t0 = time.perf_counter()
    held = np.asarray(world.held_out_starts())
    print(f"{args.task}: {len(held)} held-out starts ({time.perf_counter() - t0:.0f} s)", flush=True)
    demonstrations = [world.demonstrate(q) for q in world.initial_starts()]
    print("| task | BGMM seed | initial demonstrations | held-out success | failures | seconds |")
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        t0 = time.perf_counter()
        learner = ActiveLearner(world, seed=seed, demonstrations=list(demonstrations),
                                evaluate=lambda policy: 0.0, planner_options={"n_jobs": 1})
        policy = world.executable(learner.poe)
        outs = rollouts(task, policy, held, mode="mean", world=world.collision)  # = world.success_rate's
        reasons = Counter(o.reason for o in outs if o.reason)
        print(f"| {args.task} | {seed} | {len(demonstrations)} | {np.mean([o.success for o in outs]):.2f} | "
              f"{', '.join(f'{k} {v}' for k, v in reasons.most_common()) or '-'} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

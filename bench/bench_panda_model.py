"""Cost of the Panda's kinematic planning model against MuJoCo rollouts of the same starts, both policy spaces.

Policy: the loop's first-round executed policy, a :class:`models.BGMMPolicy`
(the task's ``n_components``) fitted on the teacher's demonstrations from the
task's initial starts, times the calibrated tracker (the product of experts).

Timed, per policy space:

* ``PandaWorld.kinematic_model().simulate(policy, starts)`` on ``--starts`` region-of-interest
  starts (how the loop's monitor and the strategies' candidates are drawn), split into the
  executed policy's ``predict`` (BGMM x tracker, and the IK layer in task space), the batched
  FK of the bodies and the contact check (broad phase + FCL);
* :func:`robot.panda.rollout.rollout` (MuJoCo) from the first ``--mujoco`` of them, one by one
  (``MuJoCo``), and the same rollouts stepped together by :func:`robot.panda.rollout.rollouts`
  (``MuJoCo*``, one policy call per period for all of them: what the held-out evaluation runs).

Printed: a table of seconds per start, milliseconds per start-step (a period of one rollout),
starts per second, and the verdict agreement on the MuJoCo starts. Drawing the starts is timed
too (the loop draws its 200 monitor starts once and 200 candidates every round). Times are wall
clock and CPU (process) time; on a shared machine the CPU column is the steadier one.

Run: ``python bench/bench_panda_model.py [--starts 200] [--mujoco 20] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from threadpoolctl import threadpool_limits  # noqa: E402

from models import BGMMPolicy, ProductOfExperts  # noqa: E402
from planner.loop import kind_tracker  # noqa: E402
from robot.panda.rollout import rollouts  # noqa: E402
from robot.panda.world import PandaWorld  # noqa: E402
from robot.tasks import load_task  # noqa: E402
from robot.tasks.loader import task_from_dict  # noqa: E402


class Clock:
    """Wall and CPU seconds accumulated by ``with clock:`` blocks."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def __enter__(self) -> "Clock":
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def timed(fn, clock: Clock):
    def wrapper(*args, **kwargs):
        with clock:
            return fn(*args, **kwargs)
    return wrapper


def world_in(task, space: str) -> PandaWorld:
    data = copy.deepcopy(task.to_dict())
    data["policy"] = {"space": space}
    return PandaWorld(task_from_dict(data, f"{task.name} ({space})"))


def fitted_policy(world: PandaWorld, demonstrations) -> ProductOfExperts:
    demos = [world.to_policy_space(d) for d in demonstrations]
    S, A = np.concatenate([d.states for d in demos]), np.concatenate([d.actions for d in demos])
    policy = BGMMPolicy(world.defaults["n_components"], random_state=0).fit(S, A)
    tracker = kind_tracker(world.stabilizer(), world.defaults).fit(S, A)
    return ProductOfExperts(policy, tracker)


def bench_model(world: PandaWorld, policy, starts: np.ndarray) -> dict:
    model = world.kinematic_model()
    model.simulate(policy, starts[:2])  # build the CasADi maps of the first sizes, as a running loop has
    parts = {"policy": Clock(), "fk": Clock(), "contact": Clock()}
    executable = world.executable

    class TimedPolicy:
        def __init__(self, inner):
            self.inner = inner

        def predict(self, Q):
            with parts["policy"]:
                return self.inner.predict(Q)

    poses, contact = model.check.poses, model.check.contact
    model.executable = lambda p: TimedPolicy(executable(p))
    model.check.poses, model.check.contact = timed(poses, parts["fk"]), timed(contact, parts["contact"])
    try:
        with Clock() as total:
            out = model.simulate(policy, starts)
    finally:
        model.executable, model.check.poses, model.check.contact = executable, poses, contact
    return {"total": total, "parts": parts, "steps": int(out.steps.sum()), "out": out}


def bench_mujoco(world: PandaWorld, policy, starts: np.ndarray) -> dict:
    """MuJoCo rollouts of ``starts`` one by one (the baseline) and stepped together
    (:func:`robot.panda.rollout.rollouts`, what the held-out evaluation runs)."""
    with Clock() as one:
        single = [world.rollout(policy, s) for s in starts]
    with Clock() as together:
        batch = rollouts(world.task, world.executable(policy), starts, world=world.collision)
    same = np.mean([a.reason == b.reason for a, b in zip(single, batch)])
    return {"total": one, "batch": together, "steps": sum(r.info["steps"] for r in single), "rollouts": single,
            "same": same}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=200, help="starts given to the model (default 200)")
    ap.add_argument("--mujoco", type=int, default=20, help="of them, rolled out in MuJoCo too (default 20)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    threadpool_limits(limits=1, user_api="blas")
    task = load_task("panda")
    worlds = {space: world_in(task, space) for space in ("task", "joint")}
    t = time.perf_counter()
    demonstrations = [worlds["task"].demonstrate(s) for s in worlds["task"].initial_starts()]
    print(f"{len(demonstrations)} teacher demonstrations: {time.perf_counter() - t:.1f} s")
    rng = np.random.default_rng(args.seed)
    with Clock() as drawing:
        starts = np.array([worlds["task"].random_start(rng) for _ in range(args.starts)])
    print(f"{args.starts} region-of-interest starts drawn: {drawing.wall:.1f} s wall, "
          f"{1e3 * drawing.cpu / args.starts:.0f} ms CPU per start")
    rows = []
    for space, world in worlds.items():
        policy = fitted_policy(world, demonstrations)
        m = bench_model(world, policy, starts)
        r = bench_mujoco(world, policy, starts[: args.mujoco])
        pred = m["out"].reasons()[: args.mujoco]
        real = [x.reason for x in r["rollouts"]]
        agree = np.mean([p == q for p, q in zip(pred, real)])
        agree_success = np.mean([(p == "") == (q == "") for p, q in zip(pred, real)])
        rows.append((space, "model", args.starts, m["steps"], m["total"], m["parts"]))
        rows.append((space, "MuJoCo", args.mujoco, r["steps"], r["total"], None))
        rows.append((space, "MuJoCo*", args.mujoco, r["steps"], r["batch"], None))
        rows.append((space, f"MuJoCo* = the same rollouts stepped together (one policy call per period): "
                            f"{r['total'].cpu / r['batch'].cpu:.1f}x less CPU, the same verdict on {r['same']:.0%}",
                     None, None, None, None))
        rows.append((space, f"agreement on the {args.mujoco} MuJoCo starts: verdict {agree:.0%}, "
                            f"success vs failure {agree_success:.0%}", None, None, None, None))
    print()
    head = (f"{'space':6} {'what':7} {'starts':>6} {'start-steps':>11} {'wall s':>7} {'CPU s':>7} "
            f"{'CPU s/start':>11} {'CPU ms/step':>11} {'starts/s':>8}   CPU split: policy / FK / contact")
    print(head)
    print("-" * len(head))
    for space, what, n, steps, clock, parts in rows:
        if n is None:
            print(f"{space:6} {what}")
            continue
        split = ""
        if parts is not None:
            split = " / ".join(f"{parts[k].cpu:.2f}" for k in ("policy", "fk", "contact"))
        print(f"{space:6} {what:7} {n:6d} {steps:11d} {clock.wall:7.2f} {clock.cpu:7.2f} {clock.cpu / n:11.4f} "
              f"{1e3 * clock.cpu / steps:11.3f} {n / clock.cpu:8.1f}   {split}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Is a Panda task's region of interest teachable? The teacher's success rate over region draws.

A region of interest is *teachable* when the simulated teacher
(:class:`robot.panda.teacher.PandaTeacher`, executed in MuJoCo) demonstrates
successfully from at least :data:`TEACHABLE_FRACTION` of the region's draws:
feasible upright starts whose cup pose lies in the region
(:class:`robot.panda.starts.RegionStartSampler`, seeded with ``seed``). The
held-out starts are region draws the teacher succeeds from, and every query a
strategy asks for is demonstrated by the same teacher: a region it fails on
often is one where neither the held-out score nor the queries mean much.

The check costs one teacher demonstration per draw (~1 s each), so it is not
part of :func:`robot.tasks.load_task`: it is explicit, run by the layout
generator (:mod:`robot.panda.layouts`), the tests of the built-in tasks, and
``python -m robot.panda.teachable TASK`` (which prints the measured fraction).
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from models.errors import ActiveBGMMError
from robot.errors import TaskError

from .feasibility import feasibility_margin
from .rollout import world_for
from .starts import RegionStartSampler
from .teacher import PandaTeacher

__all__ = ["TEACHABLE_DRAWS", "TEACHABLE_FRACTION", "Teachability", "check_teachable", "teachability"]

#: Smallest fraction of region draws the teacher must succeed from. The built-in tasks measure
#: 0.85–1.0 (``python -m robot.panda.teachable panda_box``); 0.8 leaves room for the
#: draws' sampling error (± 0.09 at 20 draws) without accepting a region the teacher fails on
#: one time in three.
TEACHABLE_FRACTION = 0.8
#: Region draws of the check (each one teacher demonstration).
TEACHABLE_DRAWS = 20


@dataclass(frozen=True)
class Teachability:
    """The outcome of :func:`teachability`.

    Attributes:
        successes: draws the teacher demonstrated successfully from.
        draws: region draws tried.
        reasons: ``reason -> count`` of the failed draws (``"contact"``, ``"tilt"``,
            ``"timeout"``, ``"no path"``, ``"infeasible"``).
        seconds: wall time of the check.
    """

    successes: int
    draws: int
    reasons: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def fraction(self) -> float:
        """``successes / draws``."""
        return self.successes / self.draws if self.draws else 0.0


def _reason(exc: Exception) -> str:
    text = str(exc)
    for key, needle in (("contact", "contact"), ("tilt", "tilted"), ("timeout", "did not reach"),
                        ("infeasible", "infeasible")):
        if needle in text:
            return key
    return "no path"


def teachability(task, draws: int = TEACHABLE_DRAWS, seed: int = 0) -> Teachability:
    """The teacher's successes over ``draws`` region draws of ``task`` (generator seeded with ``seed``).

    Raises:
        TaskError: the task declares no region of interest, or the region holds no feasible start.
    """
    if task.region_of_interest is None:
        raise TaskError(f"{task.source}: no region_of_interest to check")
    from models.errors import InfeasibleError

    t0 = time.perf_counter()
    world = world_for(task)
    sampler = RegionStartSampler(task, lambda q: feasibility_margin(task, world, q))
    teacher = PandaTeacher(task, collision=world)
    try:
        starts = sampler.draws(np.random.default_rng(seed), int(draws))
    except InfeasibleError as exc:
        raise TaskError(f"{task.source}: region_of_interest: {exc}") from None
    reasons: Counter = Counter()
    ok = 0
    for q in starts:
        try:
            teacher.demonstrate(q)
            ok += 1
        except ActiveBGMMError as exc:
            reasons[_reason(exc)] += 1
    return Teachability(ok, len(starts), dict(reasons), time.perf_counter() - t0)


def check_teachable(task, fraction: float = TEACHABLE_FRACTION, draws: int = TEACHABLE_DRAWS,
                    seed: int = 0) -> Teachability:
    """:func:`teachability`, raising when the teacher's success fraction is below ``fraction``.

    Raises:
        TaskError: ``"<source>: region_of_interest is not teachable: the teacher succeeded from
            9 of 20 region draws (0.45 < the required 0.80; failures: contact 7, tilt 4)"``.
    """
    result = teachability(task, draws, seed)
    if result.fraction < fraction:
        failures = ", ".join(f"{k} {v}" for k, v in sorted(result.reasons.items(), key=lambda kv: -kv[1]))
        raise TaskError(
            f"{task.source}: region_of_interest is not teachable: the teacher succeeded from "
            f"{result.successes} of {result.draws} region draws ({result.fraction:.2f} < the required "
            f"{fraction:.2f}; failures: {failures or 'none'})")
    return result


def main(argv=None) -> int:
    """``python -m robot.panda.teachable TASK [TASK ...] [--draws N] [--seed S]``: print each task's fraction;
    exit status 1 when one is below :data:`TEACHABLE_FRACTION`."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from robot.tasks import load_task

    p = argparse.ArgumentParser(description="The teacher's success fraction over region draws of Panda tasks.")
    p.add_argument("tasks", nargs="+", help="built-in names or task files")
    p.add_argument("--draws", type=int, default=TEACHABLE_DRAWS)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print("| task | teacher successes | fraction | required | failures | seconds |\n|---|---|---|---|---|---|")
    results = [(name, teachability(load_task(name), args.draws, args.seed)) for name in args.tasks]
    for name, r in results:
        failures = ", ".join(f"{k} {v}" for k, v in r.reasons.items()) or "-"
        print(f"| {name} | {r.successes}/{r.draws} | {r.fraction:.2f} | {TEACHABLE_FRACTION:.2f} | {failures} | "
              f"{r.seconds:.0f} |")
    return int(any(r.fraction < TEACHABLE_FRACTION for _, r in results))


if __name__ == "__main__":
    raise SystemExit(main())

"""Ship a Panda task's held-out starts with the package (``robot/tasks/held_out/``), for its dev and test splits.

The held-out starts are IK solutions kept by the teacher's check; IPOPT's last bits move with its version
and a start kept or not can flip with them, so two machines can judge one task by different starts. A
task whose starts the package ships is judged by those on every machine
(:func:`robot.panda.held_out_store.packaged_held_out_path`, re-checked for feasibility when read).

Run: ``python bench/panda_held_out.py panda_wide panda_box bench/layouts/panda_layout_0.toml ...`` (each
task's starts are generated here unless cached, then written; ``--check`` only compares).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from lc_runs import panda_test_seed  # noqa: E402


def main(argv=None) -> int:
    from robot.panda.held_out_store import packaged_held_out_path, write_starts
    from robot.panda.world import PandaWorld
    from robot.tasks import load_task

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="+")
    p.add_argument("--check", action="store_true", help="compare the shipped starts with this machine's; write nothing")
    args = p.parse_args(argv)
    differ = 0
    for name in args.tasks:
        dev = load_task(name)
        if dev.kind != "panda":
            p.error(f"{name}: not a Panda task")
        for split, task in (("dev", dev), ("test", dataclasses.replace(dev, held_out_seed=panda_test_seed(dev.held_out_seed)))):
            path = packaged_held_out_path(task)
            world = PandaWorld(task)
            if args.check:
                fresh = world.generate_held_out()
                shipped = np.load(path) if path.is_file() else None
                same = shipped is not None and np.array_equal(shipped, fresh)
                differ += not same
                print(f"{name} [{split}]: {'the same' if same else 'differs from' if shipped is not None else 'none shipped, not'} "
                      f"as generated here ({path.name})")
                continue
            starts = world.held_out_starts()
            write_starts(path, starts)
            print(f"{name} [{split}]: {len(starts)} starts -> {path}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())

"""The 2D tests' shared task: an open square without obstacles (``free_task``)."""

from __future__ import annotations

import pytest

from robot.point2d.task import Point2DTask
from robot.tasks import load_task


FREE_TOML = """
name = "free"
kind = "point2d"
dt = 0.05
[region]
low  = [-1.0, -1.0]
high = [ 1.0,  1.0]
[goal]
position  = [0.5, 0.0]
tolerance = 0.05
[demonstrations]
starts = [[-0.9, 0.0]]
[rollout]
max_time = 6.0
"""


@pytest.fixture(scope="module")
def free_task(tmp_path_factory) -> Point2DTask:
    p = tmp_path_factory.mktemp("tasks") / "free.toml"
    p.write_text(FREE_TOML, encoding="utf-8")
    return load_task(p)

"""Fixtures shared by the Panda test modules: the reduced robot model and the cup-in-a-box task.

Module-scoped, as each module had them before: every module gets its own objects.
"""

from __future__ import annotations

import pytest

from robot.panda import load_panda
from robot.tasks import load_task


@pytest.fixture(scope="module")
def panda():
    return load_panda()


@pytest.fixture(scope="module")
def task():
    return load_task("panda")

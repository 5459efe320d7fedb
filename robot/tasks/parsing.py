"""Validation helpers shared by the task parsers: every error names the source and the key."""

from __future__ import annotations

import math
import re
from pathlib import PurePath
from typing import Any

from robot.errors import TaskError

__all__ = ["TableParser"]


_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


#: Most control steps a demonstration or a rollout may take (``max_time / dt``), for every task kind.
MAX_STEPS = 200_000


class TableParser:
    """Base of the task parsers: tables with allowed / required keys, numbers, integers."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, msg: str) -> TaskError:
        return TaskError(f"{self.source}: {msg}")

    def table(self, data: Any, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(data, dict):
            raise self.fail(f"{key or 'the task'} must be a table, got {type(data).__name__}")
        prefix = f"{key}." if key else ""
        for k in data:
            if k not in allowed:
                raise self.fail(
                    f"unknown key {prefix}{k!r} (allowed in {key or 'the top level'}: "
                    f"{', '.join(sorted(allowed))})"
                )
        for k in sorted(required):
            if k not in data:
                raise self.fail(f"missing key {prefix}{k}")
        return data

    def number(self, value: Any, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"{key} must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(f"{key} must be finite, got {value!r}")
        if positive and v <= 0:
            raise self.fail(f"{key} must be > 0, got {value!r}")
        if nonneg and v < 0:
            raise self.fail(f"{key} must be >= 0, got {value!r}")
        return v

    def bounded_steps(self, key: str, seconds: float, dt: float) -> None:
        """Refuse a time limit ``key`` of more than :data:`MAX_STEPS` control periods of ``dt``."""
        if seconds / dt > MAX_STEPS:
            raise self.fail(f"{key} / dt = {seconds} / {dt} = {seconds / dt:.3g} steps, more than the limit "
                            f"{MAX_STEPS} (a demonstration or rollout would take unbounded time)")

    def task_name(self, data: dict) -> str:
        """The task's ``name`` (default: the file's stem); it names output folders, so it must be a plain name.

        Allowed: letters, digits, ``_``, ``-`` and ``.``, starting with a letter or digit, no ``..``,
        at most 100 characters (no path separator can take a run outside ``runs/``).
        """
        name = data.get("name", PurePath(self.source.replace("\\", "/")).stem or "task")
        if not isinstance(name, str) or not name:
            raise self.fail(f"name must be a non-empty string, got {name!r}")
        if len(name) > 100 or ".." in name or not _NAME.fullmatch(name):
            raise self.fail(f"name {name!r} must be a plain name (letters, digits, '_', '-', '.'; "
                            f"no path separator or '..'; at most 100 characters)")
        return name

    def integer(self, value: Any, key: str, *, minimum: int, maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"{key} must be an integer, got {value!r}")
        if value < minimum:
            raise self.fail(f"{key} must be >= {minimum}, got {value!r}")
        if maximum is not None and value > maximum:
            raise self.fail(f"{key} must be <= {maximum}, got {value!r}")
        return int(value)

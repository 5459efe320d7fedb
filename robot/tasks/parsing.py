"""Validation helpers shared by the task parsers: every error names the source and the key."""

from __future__ import annotations

import math
from typing import Any

from models.errors import TaskError

__all__ = ["TableParser"]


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

    def integer(self, value: Any, key: str, *, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"{key} must be an integer, got {value!r}")
        if value < minimum:
            raise self.fail(f"{key} must be >= {minimum}, got {value!r}")
        return int(value)

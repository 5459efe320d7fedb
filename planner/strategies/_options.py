"""Validation of strategy options: every error names the option."""

from __future__ import annotations

import math

import numpy as np

from models.errors import InvalidInputError

__all__ = ["check_bool", "check_int", "check_float"]


def check_int(name: str, value, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidInputError(f"strategy option {name!r} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise InvalidInputError(f"strategy option {name!r} must be >= {minimum}, got {value}")
    return int(value)


def check_float(name: str, value, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"strategy option {name!r} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0) or (nonneg and value < 0):
        need = "finite and > 0" if positive else "finite and >= 0" if nonneg else "finite"
        raise InvalidInputError(f"strategy option {name!r} must be {need}, got {value}")
    return value


def check_bool(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(f"strategy option {name!r} must be true or false, got {value!r}")
    return bool(value)

"""Validation of the q fit's arguments: the target functions, boxes, parameters and initial mixtures."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from models.errors import InvalidInputError
from models.mixtures import GaussianMixture

__all__ = ["check_box", "check_init", "check_p", "validate_batch", "validate_target"]


def validate_batch(batch: Any, dim: int, n_points: int, n_params: int) -> ca.Function | None:
    if batch is None:
        return None
    if not isinstance(batch, ca.Function) or batch.n_in() != 2 or batch.n_out() != 1:
        raise InvalidInputError("batch_log_target must be a casadi.Function F(X, p) -> (1, K·N)")
    if batch.size_in(0) != (dim, n_points) or batch.size_out(0) != (1, n_points):
        raise InvalidInputError(
            f"batch_log_target must map a ({dim}, {n_points}) matrix to a (1, {n_points}) row, got "
            f"{batch.size_in(0)} -> {batch.size_out(0)}"
        )
    if batch.numel_in(1) != n_params:
        raise InvalidInputError(
            f"batch_log_target's parameter input has {batch.numel_in(1)} entries, log_target's {n_params}"
        )
    return batch


def validate_target(log_target: Any, dim: int, n_params: int | None) -> int:
    if not isinstance(log_target, ca.Function):
        raise InvalidInputError(
            f"log_target must be a casadi.Function f(x, p) -> scalar, got {type(log_target).__name__}"
        )
    if log_target.n_in() not in (1, 2) or log_target.n_out() != 1:
        raise InvalidInputError(
            "log_target must have inputs (x,) or (x, p) and one output, got "
            f"{log_target.n_in()} inputs and {log_target.n_out()} outputs"
        )
    if log_target.size_in(0) != (dim, 1):
        raise InvalidInputError(
            f"log_target's first input must be a ({dim}, 1) column, got {log_target.size_in(0)}"
        )
    if log_target.size_out(0) != (1, 1):
        raise InvalidInputError(
            f"log_target must return a scalar, got shape {log_target.size_out(0)}"
        )
    inferred = log_target.numel_in(1) if log_target.n_in() == 2 else 0
    if log_target.n_in() == 2 and log_target.size2_in(1) != 1 and log_target.size1_in(1) != 0:
        raise InvalidInputError(
            f"log_target's parameter input must be a column, got {log_target.size_in(1)}"
        )
    if n_params is not None and n_params != inferred:
        raise InvalidInputError(
            f"n_params={n_params} but log_target's parameter input has {inferred} entries"
        )
    return inferred


def check_box(box: Any, name: str, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low (dim,), high (dim,))`` of a finite box with ``high > low``, or :class:`InvalidInputError`."""
    try:
        low, high = box
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a pair (low, high)") from exc
    low = np.asarray(low, dtype=float).reshape(-1)
    high = np.asarray(high, dtype=float).reshape(-1)
    if low.shape != (dim,) or high.shape != (dim,):
        raise InvalidInputError(
            f"{name} must be two arrays of length {dim}, got {low.shape} and {high.shape}"
        )
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise InvalidInputError(f"{name} must be finite")
    if np.any(high <= low):
        raise InvalidInputError(f"{name}: every high must exceed low, got {low} and {high}")
    return low, high


def check_p(p_value: Any, n_params: int) -> np.ndarray:
    """The target's parameters as a finite ``(n_params,)`` array (``None``: no parameters)."""
    p = np.asarray([] if p_value is None else p_value, dtype=float).reshape(-1)
    if p.shape != (n_params,):
        raise InvalidInputError(
            f"p_value must have {n_params} entries, got {p.size}"
        )
    if not np.all(np.isfinite(p)):
        raise InvalidInputError("p_value contains NaN or infinite entries")
    return p


def check_init(init: Any, n_components: int, dim: int) -> GaussianMixture:
    """``init`` itself when it is a :class:`GaussianMixture` of ``n_components`` components in ``dim`` dimensions."""
    if not isinstance(init, GaussianMixture):
        raise InvalidInputError(
            f"init must be a GaussianMixture, got {type(init).__name__}"
        )
    means = np.asarray(init.means)
    if means.shape != (n_components, dim):
        raise InvalidInputError(
            f"init must have {n_components} components of dimension {dim}, "
            f"got means of shape {means.shape}"
        )
    return init

"""Input checks shared by the numpy models (one place for every message)."""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

__all__ = ["as_finite_array", "as_2d", "frozen", "logsumexp"]


def as_finite_array(a, name: str, ndim: int | None = None, dtype=float) -> np.ndarray:
    """Convert ``a`` to a float array, checking finiteness and (optionally) its rank.

    Raises:
        InvalidInputError: the value is not numeric, contains NaN or infinity,
            or has the wrong number of dimensions.
    """
    try:
        arr = np.asarray(a, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric: {exc}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise InvalidInputError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} contains NaN or infinity")
    return arr


def as_2d(a, name: str, n_cols: int | None = None) -> np.ndarray:
    """A finite ``(N, D)`` array; 1-D input is rejected (ambiguous), not reshaped."""
    arr = as_finite_array(a, name)
    if arr.ndim != 2:
        raise InvalidInputError(
            f"{name} must be 2-D (n_samples, n_features), got shape {arr.shape}"
            + ("; use a[:, None] for one feature or a[None] for one sample" if arr.ndim == 1 else "")
        )
    if n_cols is not None and arr.shape[1] != n_cols:
        raise InvalidInputError(f"{name} must have {n_cols} columns, got {arr.shape[1]}")
    return arr


def frozen(a) -> np.ndarray:
    """A read-only float copy (results are immutable)."""
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


def logsumexp(a: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """``log Σ exp(a)`` along ``axis``, stable for ``-inf`` entries.

    Same result as ``scipy.special.logsumexp`` for real input, without its
    array-API dispatch, which costs ~0.5 ms per call and dominates the
    per-step policy evaluation of a rollout.
    """
    a = np.asarray(a, dtype=float)
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else np.squeeze(out, axis=axis)

"""The LASA benchmark's baselines (:mod:`lasa`): the Euler integration of a velocity field with the rollout's
stopping rules, and the peer method, ``gmr``'s Gaussian mixture regression."""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple

import numpy as np

__all__ = ["Path2D", "euler_path", "fit_gmr"]


class Path2D(NamedTuple):
    """A rolled-out path: ``states`` ``(T, 2)`` (first row the start) and why it stopped (``""``: reached)."""

    states: np.ndarray
    reason: str


def euler_path(velocity: Callable[[np.ndarray], np.ndarray], start: np.ndarray, task_mm: dict, f: float) -> Path2D:
    """``x_{t+1} = x_t + dt clip(v(x_t))`` in file units (``f`` per mm), with the rollout's stopping rules."""
    dt, limit, tol = task_mm["dt"], task_mm["max_speed"] * f, task_mm["tolerance"] * f
    low, high = task_mm["low"] * f, task_mm["high"] * f
    x = np.asarray(start, dtype=float)
    states, reason = [x], "timeout"
    for _ in range(math.ceil(task_mm["max_time"] / dt - 1e-9)):
        if math.hypot(x[0], x[1]) <= tol:
            reason = ""
            break
        u = np.asarray(velocity(x), dtype=float)
        if not np.all(np.isfinite(u)):
            reason = "invalid action"
            break
        x = x + dt * np.clip(u, -limit, limit)
        states.append(x)
        if np.any(x < low) or np.any(x > high):
            reason = "left region"
            break
    else:
        if math.hypot(x[0], x[1]) <= tol:
            reason = ""
    return Path2D(np.array(states), reason)


def fit_gmr(pairs: list[tuple[np.ndarray, np.ndarray]], n_components: int, f: float, seed: int = 0):
    """``gmr.GMM`` on ``[x, u]`` in millimetres whatever the file unit ``f`` (gmr is not unit-invariant: its
    k-means++ start and covariance regularisation are absolute numbers), as a velocity in file units;
    returns ``(velocity, seconds)``."""
    from gmr import GMM

    data = np.concatenate([np.hstack([x, u]) for x, u in pairs])
    t0 = time.perf_counter()
    gmm = GMM(n_components=n_components, random_state=seed).from_samples(data, init_params="kmeans++")
    seconds = time.perf_counter() - t0
    return (lambda x: f * gmm.predict(np.array([0, 1]), np.asarray(x, float)[None] / f)[0]), seconds

"""The baselines of ``bench/bench_query.py``: a dense grid, random feasible starts on the same time budget, and
L-BFGS-B with finite differences, each reporting the best point that passes the exact feasibility check."""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

__all__ = ["best_feasible", "grid_baseline", "lbfgsb_baseline", "random_baseline"]


def best_feasible(X: np.ndarray, values: np.ndarray, feasibility) -> tuple[int | None, int]:
    """Index of the highest value whose point passes the exact check (checked best first), and #checks."""
    for n, i in enumerate(np.argsort(-values, kind="stable"), 1):
        if np.isfinite(values[i]) and feasibility(X[i]) >= 0:
            return int(i), n
    return None, len(values)


def grid_baseline(problem, target, p, n: int) -> dict:
    t0 = time.perf_counter()
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(problem.low, problem.high)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
    values = target.evaluate(X, p)
    i, _ = best_feasible(X, values, problem.feasibility)
    seconds = time.perf_counter() - t0
    n_feasible = int(sum(problem.feasibility(x) >= 0 for x in X))  # for the table only, not timed
    return {"name": f"grid {n}x{n} ({n_feasible} feasible), best feasible",
            "log_target": float(values[i]) if i is not None else -np.inf,
            "x": X[i] if i is not None else None, "seconds": seconds}


def random_baseline(world, problem, target, p, budget: float, rng, calibrate: int = 30) -> dict:
    """Best of N random feasible configurations, N from a measured per-sample cost to match ``budget``."""
    t0 = time.perf_counter()
    for _ in range(calibrate):
        world.random_start(rng)
    per_sample = (time.perf_counter() - t0) / calibrate
    n = max(1, int(round(budget / per_sample)))
    t0 = time.perf_counter()
    X = np.array([world.random_start(rng) for _ in range(n)])
    values = target.evaluate(X, p)
    i, _ = best_feasible(X, values, problem.feasibility)
    seconds = time.perf_counter() - t0
    return {"name": f"best of N={n} random feasible ({per_sample * 1e3:.0f} ms/sample)",
            "log_target": float(values[i]) if i is not None else -np.inf,
            "x": X[i] if i is not None else None, "seconds": seconds}


def lbfgsb_baseline(problem, target, p, starts: np.ndarray) -> dict:
    t0 = time.perf_counter()
    bounds = list(zip(problem.low, problem.high))
    ends, values, nfev = [], [], 0
    for s in starts:
        r = minimize(lambda x: -float(target.evaluate(x[None], p)[0]), s, method="L-BFGS-B", bounds=bounds)
        ends.append(r.x)
        values.append(float(target.evaluate(r.x[None], p)[0]))
        nfev += r.nfev
    ends, values = np.array(ends), np.array(values)
    i, _ = best_feasible(ends, values, problem.feasibility)
    seconds = time.perf_counter() - t0
    n_feasible = int(sum(problem.feasibility(x) >= 0 for x in ends))
    return {"name": f"L-BFGS-B FD, {len(starts)} starts ({n_feasible} feasible ends, {nfev} evals)",
            "log_target": float(values[i]) if i is not None else -np.inf,
            "x": ends[i] if i is not None else None, "seconds": seconds}

"""The LASA benchmark's path metrics (:mod:`lasa`): dynamic time warping, the closest-point error and the
swept area, each against hand-checkable cases in ``tests/bench/test_lasa_bench.py``."""

from __future__ import annotations

import numpy as np

__all__ = ["CURVE_POINTS", "closest_point_error", "dtw_distance", "resample_arclength", "resample_time", "rollout_metrics",
           "swept_area"]

#: Points of the resampled curves of the closest-point error and the swept area.
CURVE_POINTS = 200


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    r"""Dynamic time warping: the mean Euclidean distance per aligned pair on the optimal warping path.

    With :math:`d_{ij} = \lVert a_i - b_j \rVert` and :math:`D_{ij} = d_{ij} + \min(D_{i-1,j},
    D_{i,j-1}, D_{i-1,j-1})`, the optimal path ends at :math:`D_{n-1,m-1}`; the result divides it by
    that path's number of pairs (ties resolved diagonal first, then ``i-1``, then ``j-1``).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    n, m = d.shape
    cost = np.full((n + 1, m + 1), np.inf)
    count = np.zeros((n + 1, m + 1), dtype=int)
    cost[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            diag, up, left = cost[i - 1, j - 1], cost[i - 1, j], cost[i, j - 1]
            if diag <= up and diag <= left:
                c, k = diag, count[i - 1, j - 1]
            elif up <= left:
                c, k = up, count[i - 1, j]
            else:
                c, k = left, count[i, j - 1]
            cost[i, j] = c + d[i - 1, j - 1]
            count[i, j] = k + 1
    return float(cost[n, m] / count[n, m])


def resample_arclength(p: np.ndarray, n: int) -> np.ndarray:
    """``n`` points equally spaced along the polyline ``p`` ``(T, 2)`` by arc length."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(p[:1], n, axis=0)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, p[:, k]) for k in range(2)], axis=1)


def resample_time(p: np.ndarray, n: int) -> np.ndarray:
    """``n`` points of ``p`` ``(T, 2)`` at equally spaced normalised times (linear interpolation)."""
    s = np.linspace(0.0, 1.0, len(p))
    q = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(q, s, p[:, k]) for k in range(2)], axis=1)


def closest_point_error(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric closest-point error: ``(mean_i min_j |a_i - b_j| + mean_j min_i |a_i - b_j|) / 2`` on the
    curves resampled by arc length."""
    a, b = resample_arclength(a, CURVE_POINTS), resample_arclength(b, CURVE_POINTS)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))


def swept_area(a: np.ndarray, b: np.ndarray) -> float:
    """Swept-error area: the summed areas of the quadrilaterals ``a_i, a_{i+1}, b_{i+1}, b_i`` of the two
    curves resampled at equal normalised times (each quadrilateral's absolute shoelace area)."""
    a, b = resample_time(a, CURVE_POINTS), resample_time(b, CURVE_POINTS)
    quad = np.stack([a[:-1], a[1:], b[1:], b[:-1]], axis=1)
    x, y = quad[..., 0], quad[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    return float(area.sum())


def rollout_metrics(path_mm: np.ndarray, demo_mm: np.ndarray, tol_mm: float, stride: int) -> dict:
    """A rollout's metrics against a demonstration (both in mm): the DTW distance to the demonstration
    subsampled by ``stride`` (the rollout's time resolution), the closest-point error, the swept area, the
    final distance to the goal (LASA's origin) and whether it is within ``tol_mm``."""
    final = float(np.linalg.norm(path_mm[-1]))
    return {"dtw": dtw_distance(path_mm, demo_mm[::stride]), "closest": closest_point_error(path_mm, demo_mm),
            "swept_area": swept_area(path_mm, demo_mm), "final": final, "reached": bool(final <= tol_mm)}

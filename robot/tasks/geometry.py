r"""Geometry the task kinds share: the exact signed distance of points to boxes."""

from __future__ import annotations

import numpy as np

__all__ = ["box_signed_distance"]


def box_signed_distance(x: np.ndarray, centers: np.ndarray, half_sizes: np.ndarray) -> np.ndarray:
    r"""Exact Euclidean signed distance of points to axis-aligned boxes, negative inside.

    With :math:`q = |x - c| - h` (componentwise),

    .. math::
        d(x) = \lVert \max(q, 0) \rVert_2 + \min(\max_i q_i, 0).

    A rotated box is the same box in its own frame: pass the points expressed in it.

    Args:
        x: ``(N, D)`` points.
        centers, half_sizes: ``(M, D)`` the boxes.

    Returns:
        ``(N, M)`` signed distances.
    """
    q = np.abs(np.asarray(x)[:, None, :] - centers) - half_sizes
    outside = np.maximum(q, 0.0)
    return np.sqrt(np.sum(outside * outside, axis=-1)) + np.minimum(q.max(axis=-1), 0.0)

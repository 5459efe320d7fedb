r"""``log(ε + Σ_i w_i k(x, y_i))``: a smooth density of the states visited by predicted-failing rollouts."""

from __future__ import annotations

import numpy as np

from models.errors import InvalidInputError

from ._kernels import PADDED_LOG_WEIGHT, KernelTerm, check_scale, kernel_lse_casadi, kernel_lse_numpy

__all__ = ["FailureVisitDensity", "arc_length_resample"]


def arc_length_resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """The points of the polyline ``path (T, D)`` at arc lengths ``0, spacing, 2·spacing, …`` (and its end).

    A path that stalls (many equal states) gives one point where it stalls; a fast one as many per unit
    length as a slow one.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    if spacing <= 0:
        raise InvalidInputError(f"spacing must be > 0, got {spacing}")
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    length = np.concatenate([[0.0], np.cumsum(steps)])
    if length[-1] == 0:
        return path[:1].copy()
    at = np.arange(0.0, length[-1], spacing)
    if length[-1] - at[-1] > 0.5 * spacing:
        at = np.append(at, length[-1])
    return np.column_stack([np.interp(at, length, path[:, d]) for d in range(path.shape[1])])


class FailureVisitDensity(KernelTerm):
    r"""The density of the states that the executed policy's predicted-failing rollouts visit.

    .. math::
        \rho(x) = \log\Big( \varepsilon + \sum_{i=1}^{M} w_i
            \exp\Big(-\frac{\lVert (x - y_i) \oslash s \rVert^2}{2 r^2}\Big) \Big),
        \qquad w_i = \frac{1}{\sqrt{2\pi}},

    where :math:`y_i` are the failing paths' states resampled at arc-length spacing :math:`r` in units of the
    extent :math:`s` (:func:`arc_length_resample`). A straight path through :math:`x` then adds
    :math:`\sum_i w_i k \approx \frac{1}{\sqrt{2\pi}} \int e^{-t^2/2r^2} dt / r = 1`: the sum counts the failing
    paths that pass within about :math:`r` of :math:`x`, each about once whatever its speed, and a stalled path
    does not pile up (the smooth form of :class:`~planner.strategies.VisitsStrategy`'s count). Where no failing
    path passes the term is :math:`\log\varepsilon`.

    The parameters have a fixed size, ``[1/(s r) (D), vec(Y) (M·D), log w (M)]`` for ``max_centres`` centres
    (unused ones have an exact zero weight), so the CasADi function is built once and :meth:`set_paths` only
    changes numbers. With more resampled states than ``max_centres``, an evenly strided subset is kept and
    its weights scaled by ``total / kept``. The derivatives are those of the log-sum-exp of Gaussian kernels
    (``planner/terms/_kernels.py``, docs/math.md §14).

    Args:
        dim: the dimension of the points (the policy's states).
        reach: :math:`r`, in units of the extent.
        max_centres: :math:`M`.
        floor: :math:`\varepsilon`, in failing paths.
    """

    name = "failure_visits"

    def __init__(self, dim: int, reach: float = 0.05, max_centres: int = 4000, floor: float = 0.01):
        super().__init__(dim, max_centres, reach=reach, floor=floor)
        self.reach, self.floor = float(reach), float(floor)
        self.set_paths([], np.ones(self.dim))

    def set_paths(self, paths, scale) -> FailureVisitDensity:
        """The centres of the failing ``paths`` (each ``(T_j, D)``, in the term's units) with extent ``scale (D,)``."""
        scale = check_scale(scale, self.dim)
        parts = [arc_length_resample(np.asarray(p, dtype=float) / scale, self.reach) * scale for p in paths]
        Y = np.concatenate(parts) if parts else np.zeros((0, self.dim))
        weight = 1.0 / np.sqrt(2 * np.pi)
        if len(Y) > self.size:
            keep = np.linspace(0, len(Y) - 1, self.size).round().astype(int)
            weight *= len(Y) / self.size
            Y = Y[keep]
        self._used = len(Y)
        centres = np.zeros((self.size, self.dim))
        centres[: len(Y)] = Y
        logw = np.full(self.size, PADDED_LOG_WEIGHT)
        logw[: len(Y)] = np.log(weight)
        self._p = np.concatenate([1.0 / (scale * self.reach), centres.ravel(), logw])
        return self

    def batch_expression(self, X, p):
        return kernel_lse_casadi(X, p, self.dim, self.size, np.log(self.floor))

    def _derivatives(self, X, p, hessian: bool):
        return kernel_lse_numpy(X, p, self.dim, self.size, np.log(self.floor), hessian=hessian)

"""A fitted BGMM's variational posterior as plain data: what a warm-started refit starts from.

A refit warm-started from an earlier fit (:meth:`models.bgmm.BGMMPolicy.fit` ``init``, docs/math.md §10)
reads the earlier fit's variational posterior only: scikit-learn's ``weight_concentration_``,
``mean_precision_``, ``means_``, ``degrees_of_freedom_``, ``covariances_``, ``precisions_cholesky_``,
``converged_`` and ``lower_bound_``. :class:`VariationalPosterior` holds them, immutable, and writes them to
and reads them from JSON-ready lists exactly (a float64 written by ``repr`` reads back to the same bits),
so that a learner continued in another process warm-starts from the same numbers.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidInputError

__all__ = ["VariationalPosterior", "data_digest"]

#: The arrays of the posterior, with their shapes in terms of (components K, joint dimension D).
_ARRAYS = {"mean_precision_": ("K",), "means_": ("K", "D"), "degrees_of_freedom_": ("K",),
           "covariances_": ("K", "D", "D"), "precisions_cholesky_": ("K", "D", "D")}


def data_digest(states: np.ndarray, actions: np.ndarray) -> str:
    """A digest of the exact bytes of a fit's data (float64, C order): equal digests, the same data."""
    h = hashlib.sha256()
    for a in (states, actions):
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class VariationalPosterior:
    """The variational posterior of a fitted ``BayesianGaussianMixture`` (``covariance_type="full"``).

    Attributes:
        n_states, n_actions: the state and action dimensions of the policy it belongs to.
        weight_concentration: the Dirichlet (process) parameters: a tuple of two ``(K,)`` arrays for
            ``dirichlet_process``, one ``(K,)`` array for ``dirichlet_distribution``.
        arrays: :data:`_ARRAYS`' arrays by scikit-learn's attribute name.
        converged, lower_bound: the fit's convergence flag and its evidence lower bound.
    """

    n_states: int
    n_actions: int
    weight_concentration: Any
    arrays: dict
    converged: bool
    lower_bound: float

    @property
    def n_components(self) -> int:
        return int(self.arrays["means_"].shape[0])

    @classmethod
    def of(cls, policy) -> "VariationalPosterior":
        """The posterior of a fitted :class:`~models.bgmm.BGMMPolicy` (copied)."""
        if not hasattr(policy, "bgmm_"):
            raise InvalidInputError(f"a warm start needs a fitted BGMMPolicy, got {policy!r}")
        b = policy.bgmm_
        wc = b.weight_concentration_
        wc = tuple(np.array(w, dtype=float) for w in wc) if isinstance(wc, tuple) else np.array(wc, dtype=float)
        return cls(int(policy.n_states_), int(policy.n_actions_), wc,
                   {name: np.array(getattr(b, name), dtype=float) for name in _ARRAYS},
                   bool(b.converged_), float(b.lower_bound_))

    def set_on(self, bgmm) -> None:
        """Write the posterior into an unfitted ``BayesianGaussianMixture`` as its EM iterations' start
        (copies; scikit-learn then skips its own initialisation under ``warm_start``)."""
        wc = self.weight_concentration
        bgmm.weight_concentration_ = tuple(w.copy() for w in wc) if isinstance(wc, tuple) else wc.copy()
        for name, a in self.arrays.items():
            setattr(bgmm, name, a.copy())
        bgmm.converged_ = self.converged
        bgmm.lower_bound_ = self.lower_bound

    def to_dict(self) -> dict:
        """JSON-ready: every number a Python float (exact under ``json``)."""
        wc = self.weight_concentration
        return {"n_states": self.n_states, "n_actions": self.n_actions,
                "weight_concentration": [w.tolist() for w in wc] if isinstance(wc, tuple) else wc.tolist(),
                "weight_concentration_type": "dirichlet_process" if isinstance(wc, tuple) else "dirichlet_distribution",
                **{name: a.tolist() for name, a in self.arrays.items()},
                "converged": self.converged, "lower_bound": self.lower_bound}

    @classmethod
    def from_dict(cls, data: dict) -> "VariationalPosterior":
        """The inverse of :meth:`to_dict`, checked: a missing field, a wrong shape or a non-finite number
        raises :class:`~models.errors.InvalidInputError` naming it."""
        if not isinstance(data, dict):
            raise InvalidInputError(f"a variational posterior must be a mapping, got {type(data).__name__}")
        missing = [k for k in ("n_states", "n_actions", "weight_concentration", "weight_concentration_type",
                               "converged", "lower_bound", *_ARRAYS) if k not in data]
        if missing:
            raise InvalidInputError(f"variational posterior: missing field(s) {', '.join(missing)}")
        n_states, n_actions = data["n_states"], data["n_actions"]
        for key, v in (("n_states", n_states), ("n_actions", n_actions)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"variational posterior: {key} must be an integer >= 1, got {v!r}")
        arrays = {name: _finite(name, data[name]) for name in _ARRAYS}
        k, d = arrays["means_"].shape[0] if arrays["means_"].ndim == 2 else -1, n_states + n_actions
        for name, dims in _ARRAYS.items():
            want = tuple({"K": k, "D": d}[s] for s in dims)
            if arrays[name].shape != want:
                raise InvalidInputError(f"variational posterior: {name} has shape {arrays[name].shape}, "
                                        f"expected {want} ({d} = {n_states} states + {n_actions} actions)")
        kind = data["weight_concentration_type"]
        if kind == "dirichlet_process":
            if not isinstance(data["weight_concentration"], list) or len(data["weight_concentration"]) != 2:
                raise InvalidInputError("variational posterior: a Dirichlet process's weight_concentration is two arrays")
            wc = tuple(_finite("weight_concentration", w) for w in data["weight_concentration"])
        elif kind == "dirichlet_distribution":
            wc = (_finite("weight_concentration", data["weight_concentration"]),)
        else:
            raise InvalidInputError(f"variational posterior: unknown weight_concentration_type {kind!r}")
        if any(w.shape != (k,) for w in wc):
            raise InvalidInputError(f"variational posterior: weight_concentration must have {k} entries per array")
        lower = data["lower_bound"]
        if isinstance(lower, bool) or not isinstance(lower, (int, float)) or not np.isfinite(lower):
            raise InvalidInputError(f"variational posterior: lower_bound must be a finite number, got {lower!r}")
        return cls(n_states, n_actions, wc if kind == "dirichlet_process" else wc[0], arrays,
                   bool(data["converged"]), float(lower))


def _finite(name: str, value) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"variational posterior: {name} is not an array of numbers") from None
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"variational posterior: {name} holds a non-finite number")
    return a

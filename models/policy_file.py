"""The executed policy as a JSON file: written by a session's ``export``, read back by :func:`load_policy`.

The file is plain JSON, readable without this package (docs/guide.md, "The exported policy")::

    format        "active-bgmm-policy";  version  1
    length_unit   ℓ: the policy acts on x / ℓ and its actions are multiplied by ℓ (docs/math.md, "Units")
    n_states, n_actions
    predictive    the BGMM's Student-t predictive over [x, u] in the policy's units:
                  weights (K,), locations (K, D), scales (K, D, D), dofs (K,)
    tracker       goal (Du,), dt, gain K (Du, Dx), and the covariance model:
                  {"kind": "fixed", "covariance": (Du, Du)} or
                  {"kind": "calibrated", "axes": "isotropic" | "per-axis", "slope": a, "offset": b, "floor": b_min}
                  (Σ_s(x) = (a ‖x − goal‖² + b) I, per axis diag_j(a_j d² + b_j)), and optionally
                  "local_inflation": c, Σ_s(x) times 1 + c exp(−½ min_k δ_k²(x)) (δ_k² the conditioning's)
    stabilizer    which tracker the executed policy uses (a name of planner.kinds.STABILIZERS but "auto")
    part          the BGMM conditional's part in the product ("total")
    goal_ball     null, or {"goal": (Du,), "radius": r, "rate": κ} in the policy's units: inside
                  ‖e‖ <= r (e = x/ℓ − goal) the action u is replaced by
                  u − max(0, eᵀu + κ‖e‖²) / ‖e‖² · e

The action at a state ``x`` (task units) is ``ℓ · u`` with ``u`` the mean of the product of the
moment-matched BGMM conditional at ``x / ℓ`` and the tracker's Gaussian there, projected by the goal
ball (docs/math.md §2, §8).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ._validation import as_finite_array, frozen
from .conditioning import TMixtureConditioner
from .errors import InvalidInputError
from .goal_ball import GoalBall
from .local_tracker import LocalTracker
from .mixtures import StudentTMixture
from .poe import CalibratedTracker, LinearTracker, ProductOfExperts

__all__ = ["FORMAT", "VERSION", "ExecutedPolicy", "load_policy", "policy_to_dict"]

FORMAT = "active-bgmm-policy"
VERSION = 1


class _PredictivePolicy:
    """``p(u | x)`` of a stored Student-t predictive (what :class:`~models.bgmm.BGMMPolicy` conditions)."""

    def __init__(self, predictive: StudentTMixture, n_states: int):
        self.predictive_ = predictive
        self.n_states_ = int(n_states)
        self.n_actions_ = predictive.dim - self.n_states_
        self._conditioner = TMixtureConditioner(predictive, self.n_states_)

    def condition(self, x):
        return self._conditioner.condition(x)

    def predict(self, X) -> np.ndarray:
        return self.condition(X).mean()


class ExecutedPolicy:
    """A product of experts in the task file's units: ``u(x) = ℓ · poe(x / ℓ)``.

    Attributes:
        poe: the :class:`~models.poe.ProductOfExperts` in the policy's units.
        length_unit: ``ℓ``.
        stabilizer: the tracker's covariance model (``"calibrated"`` or ``"fixed"``).
    """

    def __init__(self, poe: ProductOfExperts, length_unit: float = 1.0, stabilizer: str = ""):
        if isinstance(length_unit, bool) or not (math.isfinite(length_unit) and length_unit > 0):
            raise InvalidInputError(f"length_unit must be finite and > 0, got {length_unit!r}")
        self.poe = poe
        self.length_unit = float(length_unit)
        self.stabilizer = stabilizer

    def predict(self, X) -> np.ndarray:
        """Mean actions ``(N, Du)`` at states ``(N, Dx)`` (or ``(Du,)`` at ``(Dx,)``), in the task's units."""
        X = as_finite_array(X, "x")
        return self.length_unit * self.poe.predict(X / self.length_unit)


def _tracker_dict(tracker) -> dict:
    if isinstance(tracker, LocalTracker):
        return _tracker_dict(tracker.tracker) | {"local_inflation": tracker.inflation}
    base = tracker.tracker if isinstance(tracker, CalibratedTracker) else tracker
    out = {"goal": np.asarray(base.goal).tolist(), "dt": float(base.dt), "gain": np.asarray(base.gain).tolist()}
    if isinstance(tracker, CalibratedTracker):
        return out | {"kind": "calibrated", "axes": tracker.axes, "floor": tracker.floor,
                      "slope": np.asarray(tracker.slope_).tolist(), "offset": np.asarray(tracker.offset_).tolist()}
    return out | {"kind": "fixed", "covariance": np.asarray(base.covariance).tolist()}


def policy_to_dict(poe: ProductOfExperts, *, length_unit: float = 1.0, stabilizer: str = "") -> dict:
    """The JSON table of an executed policy (the module docstring's fields)."""
    pred = poe.policy.predictive_
    return {
        "format": FORMAT, "version": VERSION, "length_unit": float(length_unit),
        "n_states": int(poe.policy.n_states_), "n_actions": int(poe.policy.n_actions_),
        "predictive": {"weights": pred.weights.tolist(), "locations": pred.locations.tolist(),
                       "scales": pred.scales.tolist(), "dofs": pred.dofs.tolist()},
        "tracker": _tracker_dict(poe.tracker), "stabilizer": stabilizer, "part": poe.part,
        "goal_ball": None if poe.goal_ball is None else poe.goal_ball.to_dict(),
    }


def _linear(t: dict) -> LinearTracker:
    """A :class:`LinearTracker` with the stored gain and covariance (no Riccati solve)."""
    tracker = LinearTracker.__new__(LinearTracker)
    tracker.goal = frozen(as_finite_array(t["goal"], "tracker.goal", ndim=1))
    tracker.dt = float(t["dt"])
    tracker.gain = frozen(as_finite_array(t["gain"], "tracker.gain", ndim=2))
    d = tracker.goal.shape[0]
    cov = t.get("covariance")
    tracker.covariance = frozen(np.eye(d) if cov is None else as_finite_array(cov, "tracker.covariance", ndim=2))
    return tracker


def policy_from_dict(data: dict) -> ExecutedPolicy:
    """The :class:`ExecutedPolicy` of :func:`policy_to_dict`'s table.

    Raises:
        InvalidInputError: another format or version, a missing field, or inconsistent shapes.
    """
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InvalidInputError(f"not an {FORMAT} file")
    if data.get("version") != VERSION:
        raise InvalidInputError(f"policy file version {data.get('version')!r}, this tool reads {VERSION}")
    try:
        p, t = data["predictive"], data["tracker"]
        predictive = StudentTMixture(p["weights"], p["locations"], p["scales"], p["dofs"])
        policy = _PredictivePolicy(predictive, data["n_states"])
        base = _linear(t)
        if t["kind"] == "calibrated":
            tracker = CalibratedTracker(base, floor=t["floor"], axes=t["axes"])
            slope, offset = np.asarray(t["slope"], dtype=float), np.asarray(t["offset"], dtype=float)
            tracker.slope_ = float(slope) if t["axes"] == "isotropic" else frozen(slope)
            tracker.offset_ = float(offset) if t["axes"] == "isotropic" else frozen(offset)
        elif t["kind"] == "fixed":
            tracker = base
        else:
            raise InvalidInputError(f"unknown tracker kind {t['kind']!r}")
        if t.get("local_inflation") is not None:
            if t["kind"] != "calibrated":
                raise InvalidInputError("local_inflation needs a calibrated tracker")
            tracker = LocalTracker.of_policy(tracker, policy, t["local_inflation"])
        if policy.n_actions_ != base.goal.shape[0] or base.gain.shape != (policy.n_actions_, policy.n_states_):
            raise InvalidInputError(f"the tracker's goal {base.goal.shape} and gain {base.gain.shape} do not fit "
                                    f"{policy.n_states_} states and {policy.n_actions_} actions")
        ball = data.get("goal_ball")
        ball = None if ball is None else GoalBall.from_dict(ball)
        if ball is not None and ball.goal.shape != base.goal.shape:
            raise InvalidInputError(f"the goal ball's goal {ball.goal.shape} does not fit {policy.n_actions_} actions")
        return ExecutedPolicy(ProductOfExperts(policy, tracker, part=data.get("part", "total"), goal_ball=ball),
                              float(data["length_unit"]), str(data.get("stabilizer", "")))
    except KeyError as exc:
        raise InvalidInputError(f"policy file: missing field {exc}") from None


def load_policy(path: str | Path) -> ExecutedPolicy:
    """The executed policy of a file written by ``session export`` (:func:`policy_to_dict`).

    Raises:
        InvalidInputError: the file is missing, not JSON, or not a policy file (the message names it).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidInputError(f"{path}: cannot read the policy file ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{path}: not a JSON policy file ({exc})") from None
    try:
        return policy_from_dict(data)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{path}: {exc}") from None

"""Immutable records of what the simulated world produced, and what a planning model predicts:
demonstrations, rollouts, predicted outcomes."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.errors import InvalidInputError
from planner.parallel import check_jobs, chunks, fork_map

__all__ = ["Demonstration", "Outcomes", "Rollout", "RolloutBatch"]


def _frozen(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Demonstration:
    """One demonstration recorded from the simulation at the control period ``dt``.

    Attributes:
        states: ``(T, Dx)`` states ``x_t`` read from the simulator.
        actions: ``(T, Du)`` commands ``u_t`` applied at ``x_t``.
        start: ``(Dx,)`` the start the teacher was asked to demonstrate from.
        dt: control period in seconds.
        reached: whether the final state satisfies the task's goal condition.
        info: small JSON-serialisable extras (planner statistics, reasons).
    """

    states: np.ndarray
    actions: np.ndarray
    start: np.ndarray
    dt: float
    reached: bool
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", _frozen(self.states))
        object.__setattr__(self, "actions", _frozen(self.actions))
        object.__setattr__(self, "start", _frozen(self.start))
        if self.states.ndim != 2 or self.actions.ndim != 2 or len(self.states) != len(self.actions):
            raise ValueError(
                f"Demonstration needs states (T, Dx) and actions (T, Du) with the same T, "
                f"got {self.states.shape} and {self.actions.shape}"
            )

    def to_dict(self) -> dict:
        return {
            "states": self.states.tolist(),
            "actions": self.actions.tolist(),
            "start": self.start.tolist(),
            "dt": float(self.dt),
            "reached": bool(self.reached),
            "info": dict(self.info),
        }


@dataclass(frozen=True)
class Rollout:
    """A policy executed in the simulator from one start.

    Attributes:
        states: ``(T, Dx)`` visited states (first row is the start).
        actions: ``(T-1, Du)`` or ``(T, Du)`` commands applied.
        success: reached the goal within tolerance and time, with no contact
            (and, for the robot arm, upright throughout).
        reached: goal condition satisfied at the end.
        collided: MuJoCo reported a contact with an obstacle.
        reason: a short human-readable reason when not successful ("" otherwise).
    """

    states: np.ndarray
    actions: np.ndarray
    success: bool
    reached: bool
    collided: bool
    reason: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", _frozen(self.states))
        object.__setattr__(self, "actions", _frozen(self.actions))

    def to_dict(self) -> dict:
        return {
            "states": self.states.tolist(),
            "actions": self.actions.tolist(),
            "success": bool(self.success),
            "reached": bool(self.reached),
            "collided": bool(self.collided),
            "reason": self.reason,
            "info": dict(self.info),
        }


@dataclass(frozen=True)
class Outcomes:
    """A task's planning model's predicted rollouts from a batch of starts (:class:`planner.planning_model.PlanningModel`).

    Attributes:
        starts: ``(N, D)`` starts.
        verdicts: ``(N,)`` codes into ``names``.
        steps: ``(N,)`` control periods executed.
        names: the verdict of each code, ``names[0] == "success"`` (the others as the task's
            :class:`Rollout` reasons).
        paths: per start, the ``(T_i + 1, Dx)`` visited states in the policy's state
            (``None`` unless recorded).
        configurations: per start, the ``(T_i + 1, Dq)`` visited robot configurations, where
            the model records them beside ``paths`` (the Panda's joint configurations; ``None``
            unless recorded, and in the 2D task, whose states are its configurations).
    """

    starts: np.ndarray
    verdicts: np.ndarray
    steps: np.ndarray
    names: tuple[str, ...]
    paths: tuple[np.ndarray, ...] | None = None
    configurations: tuple[np.ndarray, ...] | None = None

    @property
    def success(self) -> np.ndarray:
        """``(N,)`` mask of the predicted successes."""
        return self.verdicts == 0

    @staticmethod
    def concatenate(parts) -> Outcomes:
        """The outcomes of ``parts`` (batches of one model, same ``names``) as one, rows in order."""
        parts = list(parts)
        if not parts or any(p.names != parts[0].names for p in parts):
            raise InvalidInputError("Outcomes.concatenate: needs one or more batches with the same verdict names")

        def joined(name):
            values = [getattr(p, name) for p in parts]
            return None if any(v is None for v in values) else tuple(x for v in values for x in v)

        return Outcomes(np.concatenate([p.starts for p in parts]), np.concatenate([p.verdicts for p in parts]),
                        np.concatenate([p.steps for p in parts]), parts[0].names, joined("paths"),
                        joined("configurations"))

    def reasons(self) -> list[str]:
        """The verdict of each start by name (``""`` for a success, as in :class:`Rollout`)."""
        return ["" if v == 0 else self.names[v] for v in self.verdicts]


class SplitRollouts:
    """What a batched planning model adds to split its rollouts over processes (the Panda's model).

    The model's ``_simulate(policy, starts, record, max_time)`` rolls a batch out in this
    process; :meth:`_rollouts` calls it on ``n_jobs`` contiguous parts of the starts in forked
    processes (:func:`planner.parallel.fork_map`) and joins their :class:`Outcomes` in order.
    The rollouts are independent, so the verdicts and lengths are those of one process and the
    paths equal to rounding (a batch's matrix products round by the batch's size, ~1e-16).

    It pays where a rollout step's cost grows with the batch (the Panda: FCL calls and IK per row),
    not where numpy's per-step overhead dominates (the 2D model, which keeps one process); timings
    in docs/benchmarks.md.
    """

    n_jobs: int = 1

    def parallel(self, n_jobs: int):
        """This model with its rollouts split over ``n_jobs`` processes (the same outcomes, to rounding)."""
        model = copy.copy(self)
        model.n_jobs = check_jobs(n_jobs)
        return model

    def _rollouts(self, policy, starts, record: bool, max_time) -> Outcomes:
        if self.n_jobs > 1 and np.ndim(starts) == 2 and len(starts) > 1:
            S = np.asarray(starts, dtype=float)
            parts = fork_map(lambda rows: self._simulate(policy, S[rows], record, max_time),
                             chunks(len(S), self.n_jobs), self.n_jobs, what="rollout batches")
            return Outcomes.concatenate(parts)
        return self._simulate(policy, starts, record, max_time)


class RolloutBatch:
    """The bookkeeping of a planning model's rollouts stepped together: who still runs, verdicts, steps.

    Every rollout runs until it is stopped with a verdict, or ends with ``"timeout"``
    after ``⌈max_time / dt⌉`` periods.

    Args:
        starts: ``(N, D)`` finite starts.
        names: the verdicts (:attr:`Outcomes.names`; ``"success"`` first, with ``"timeout"``
            and ``"invalid action"``).
        max_time: time limit (s, finite and > 0); dt: control period (s).

    Attributes:
        states: ``(N, D)`` each rollout's current state (a copy of ``starts``, to update in place).

    Raises:
        InvalidInputError: ``starts`` is not a finite ``(N, D)`` array, or ``max_time`` is not finite and > 0.
    """

    def __init__(self, starts, dim: int, names: tuple[str, ...], max_time: float, dt: float) -> None:
        X = np.array(starts, dtype=float)
        if X.ndim != 2 or X.shape[1] != dim or not np.all(np.isfinite(X)):
            raise InvalidInputError(f"starts must be a finite (N, {dim}) array, got shape {X.shape}")
        max_time = float(max_time)
        if not (math.isfinite(max_time) and max_time > 0):
            raise InvalidInputError(f"max_time must be finite and > 0, got {max_time!r}")
        self.starts, self.states, self.names = X.copy(), X, names
        self.n_steps = math.ceil(max_time / dt - 1e-9)
        self.verdicts = np.full(len(X), names.index("timeout"))
        self.steps = np.zeros(len(X), dtype=int)
        self.active = np.ones(len(X), dtype=bool)

    def running(self) -> np.ndarray:
        """Indices of the rollouts still running."""
        return np.flatnonzero(self.active)

    def stop(self, idx: np.ndarray, mask, verdict: str) -> np.ndarray:
        """End the rollouts ``idx[mask]`` with ``verdict``; returns the others, ``idx[~mask]``."""
        mask = np.asarray(mask, dtype=bool)
        self.verdicts[idx[mask]] = self.names.index(verdict)
        self.active[idx[mask]] = False
        return idx[~mask]

    def commands(self, policy, idx: np.ndarray, dim: int, what: str) -> tuple[np.ndarray, np.ndarray]:
        """``policy.predict`` at the states ``idx``; non-finite rows end as ``"invalid action"``.

        Returns:
            ``(idx, U)``: the rollouts that go on and their ``(len(idx), dim)`` commands.

        Raises:
            InvalidInputError: the prediction is not ``(len(idx), dim)`` (``what`` names the policy).
        """
        U = np.asarray(policy.predict(self.states[idx]), dtype=float)
        if U.shape != (len(idx), dim):
            raise InvalidInputError(f"{what} must return ({len(idx)}, {dim}), got {U.shape}")
        finite = np.all(np.isfinite(U), axis=1)
        return self.stop(idx, ~finite, "invalid action"), U[finite]

    def outcomes(self, **records) -> Outcomes:
        """The :class:`Outcomes` so far (``records``: ``paths``, ``configurations``)."""
        return Outcomes(starts=self.starts.copy(), verdicts=self.verdicts, steps=self.steps, names=self.names,
                        **records)

"""Immutable records of what the simulated world produced: demonstrations and rollouts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Demonstration", "Rollout"]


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

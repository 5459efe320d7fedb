"""How well an executed policy reproduces the demonstrations it was shown (docs/math.md §10, "Fidelity")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.errors import InvalidInputError

__all__ = ["Reproduction", "path_distance", "reproduce", "reproduction_errors"]


def path_distance(path, reference) -> float:
    r"""The symmetric mean closest-point distance of two paths (docs/math.md §10):

    .. math::
        e(P, R) = \tfrac12 \Big( \tfrac{1}{|P|} \sum_{p \in P} \min_{r \in R} \lVert p - r \rVert
                 + \tfrac{1}{|R|} \sum_{r \in R} \min_{p \in P} \lVert p - r \rVert \Big).

    Zero iff the two point sets coincide; a path that stops short of the reference's end, or
    cuts a corner of it, pays for the reference's points it misses.

    Args:
        path, reference: ``(T, D)`` and ``(S, D)`` states, ``T, S >= 1``.

    Raises:
        InvalidInputError: empty, non-finite or mismatched paths.
    """
    p, r = np.asarray(path, dtype=float), np.asarray(reference, dtype=float)
    if p.ndim != 2 or r.ndim != 2 or p.shape[1] != r.shape[1] or not len(p) or not len(r):
        raise InvalidInputError(f"path_distance needs (T, D) and (S, D) paths, got {p.shape} and {r.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
        raise InvalidInputError("path_distance: paths must be finite")
    d = np.sqrt(((p[:, None, :] - r[None, :, :]) ** 2).sum(axis=2))
    return float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))


@dataclass(frozen=True)
class Reproduction:
    """The planning model's rollouts of a policy from the demonstrations' starts, against the demonstrations.

    Attributes:
        errors: ``(N,)`` each rollout's :func:`path_distance` to its demonstration (the policy's state units).
        reached: ``(N,)`` whether each rollout reached the goal (the model's own success).
    """

    errors: np.ndarray
    reached: np.ndarray

    @property
    def error(self) -> float:
        """The fidelity monitor's value: the mean of :attr:`errors`."""
        return float(np.mean(self.errors))

    @property
    def reached_fraction(self) -> float:
        """The fraction of the demonstrations' starts from which the policy reaches the goal."""
        return float(np.mean(self.reached))


def reproduce(model, policy, starts, references) -> Reproduction:
    """The planning ``model``'s rollouts of ``policy`` from each demonstration's start: each one's
    :func:`path_distance` to its demonstration and whether it reached the goal (needs no teacher and no
    simulator).

    Args:
        model: a planning model (``simulate(policy, starts, record=True)`` with ``Outcomes.paths``
            in the policy's state space and ``Outcomes.success``).
        policy: the executed policy.
        starts: ``(N, Dq)`` the demonstrations' starts, in the model's start space.
        references: ``N`` arrays of demonstrated states, in the policy's state space.

    Raises:
        InvalidInputError: as many starts as references are needed.
    """
    starts = np.asarray(starts, dtype=float)
    if len(starts) != len(references):
        raise InvalidInputError(f"reproduction_errors: {len(starts)} starts for {len(references)} demonstrations")
    out = model.simulate(policy, starts, record=True)
    errors = np.array([path_distance(p, r) for p, r in zip(out.paths, references)])
    return Reproduction(errors=errors, reached=np.asarray(out.success, dtype=bool).copy())


def reproduction_errors(model, policy, starts, references) -> np.ndarray:
    """``(N,)`` the errors of :func:`reproduce` (in the policy's state units)."""
    return reproduce(model, policy, starts, references).errors

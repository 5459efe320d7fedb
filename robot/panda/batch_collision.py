r"""Which configurations of a batch put the Panda in contact: an oriented-box broad phase, then FCL.

The exact question is the one of :class:`robot.panda.collision.CollisionWorld`:
is some pair's signed distance ``d_k(q) < 0``? Asking FCL for all 104 signed
distances costs milliseconds per configuration, so for ``N`` configurations
at once

1. the forward kinematics of every body frame ``ᵒM_b(q) = ᵒM_{j(b)}(q) · ʲM_b``
   runs as one CasADi map over the batch (:func:`robot.panda.kinematics.symbolic_fk`);
2. every pair whose bounding boxes (:attr:`CollisionBody.bounds`, the task's
   obstacle boxes) have a separating axis is disjoint — proved, no FCL call
   (:func:`robot.panda.oriented_box.boxes_overlap`, vectorised over ``N × pairs``);
3. the remaining pairs of a configuration get FCL's boolean ``collide`` on
   the world's own shapes, until one intersects.

Steps 2 and 3 together answer exactly what the signed distances answer
(``tests/robot/panda/test_panda_planning_model.py`` checks it against
:meth:`CollisionWorld.distances`); the broad phase only decides where FCL is asked.
"""

from __future__ import annotations

import casadi as ca
import fcl
import numpy as np

from models.errors import InvalidInputError

from .collision import CUP, CollisionWorld
from .kinematics import symbolic_fk
from .oriented_box import boxes_overlap

__all__ = ["BatchCollisionCheck", "BodyPoses"]


class BodyPoses:
    """Batched world poses ``(R (N, B, 3, 3), p (N, B, 3))`` of the bodies of a :class:`CollisionWorld`.

    Args:
        world: the collision world (its bodies, parent joints and placements).
    """

    def __init__(self, world: CollisionWorld) -> None:
        panda = world.panda
        self.nq = int(panda.nq)
        self.bodies = world.bodies
        self.cup = next(i for i, b in enumerate(self.bodies) if b.name == CUP)
        q = ca.SX.sym("q", self.nq)
        out = []
        for body in self.bodies:
            frame = panda.model.names[body.joint]  # pinocchio names a joint's frame after the joint
            if body.joint == 0:
                M = body.placement
                R, p = ca.DM(np.asarray(M.rotation)), ca.DM(np.asarray(M.translation))
            else:
                p, R = symbolic_fk(panda, frame, body.placement)(q)
            out += [ca.reshape(R, 9, 1), p]
        self.function = ca.Function("body_poses", [q], [ca.vertcat(*out)], {"cse": True})
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(R (N, B, 3, 3), p (N, B, 3))`` at the ``(N, 7)`` configurations ``Q``."""
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq or not np.all(np.isfinite(Q)):
            raise InvalidInputError(f"configurations must be a finite (N, {self.nq}) array, got shape {Q.shape}")
        n = len(Q)
        if n == 0:
            return np.zeros((0, len(self.bodies), 3, 3)), np.zeros((0, len(self.bodies), 3))
        if n not in self._maps:
            self._maps[n] = self.function.map(n)
        Y = self._maps[n](Q.T).full().T.reshape(n, len(self.bodies), 12)
        # CasADi reshapes column-major: the 9 entries are R's columns
        R = Y[:, :, :9].reshape(n, len(self.bodies), 3, 3).swapaxes(-1, -2)
        return R, Y[:, :, 9:]


class BatchCollisionCheck:
    """``Q (N, 7) -> (N,)`` whether some pair of ``world`` penetrates (FCL signed distance ``< 0``).

    See the module docstring. Not thread-safe (it moves its own FCL objects in place).

    Args:
        world: the task's collision world.
    """

    def __init__(self, world: CollisionWorld) -> None:
        self.world = world
        self.poses = BodyPoses(world)
        bodies, obstacles = world.bodies, world.obstacles
        self._objects = [fcl.CollisionObject(b.geometry, fcl.Transform()) for b in bodies]
        self._obstacles = [fcl.CollisionObject(fcl.Box(*o.size), fcl.Transform(o.rotation, o.position))
                           for o in obstacles]
        pairs = world.pair_indices
        self._a = np.array([a for a, _, _ in pairs], dtype=int)
        self._b = np.array([b for _, b, _ in pairs], dtype=int)
        self._b_obstacle = np.array([o for _, _, o in pairs], dtype=bool)
        self._half = np.array([b.bounds.half for b in bodies])
        self._radius = np.linalg.norm(self._half, axis=1)  # the sphere around each body's box
        self._local_centre = np.array([b.bounds.centre for b in bodies])
        self._local_axes = np.array([b.bounds.axes for b in bodies])
        # obstacle boxes are fixed, one row per (body, obstacle) pair
        self._obstacle_pairs = np.flatnonzero(self._b_obstacle)
        ob = self._b[self._obstacle_pairs]
        self._obstacle_box = (np.array([obstacles[k].position for k in ob]).reshape(-1, 3),
                              np.array([obstacles[k].rotation for k in ob]).reshape(-1, 3, 3),
                              np.array([obstacles[k].size / 2 for k in ob]).reshape(-1, 3))
        self._self_pairs = np.flatnonzero(~self._b_obstacle)
        self._request = fcl.CollisionRequest()

    def candidates(self, R: np.ndarray, p: np.ndarray, inflate: float = 0.0) -> np.ndarray:
        """``(N, n_pairs)`` whether each pair's boxes overlap, for body poses ``(R, p)`` of :class:`BodyPoses`.

        A cheaper test first: each body's box lies in the sphere of radius ``‖e‖`` about its centre, so a
        pair is disjoint when that sphere misses the obstacle's box (or the other body's sphere); the
        separating-axis test runs on the rest.

        With ``inflate = δ > 0`` the second box of each pair (the obstacle's, or the other body's) is
        grown by ``δ`` along each of its axes; it then contains every point within ``δ`` of the
        box, so ``False`` proves the pair's signed distance ``> δ``.
        """
        inflate = float(inflate)
        if not (np.isfinite(inflate) and inflate >= 0):
            raise InvalidInputError(f"inflate must be finite and >= 0, got {inflate!r}")
        n = len(R)
        centre = p + np.einsum("nbij,bj->nbi", R, self._local_centre)
        a, b = self._a, self._b
        maybe = np.zeros((n, len(a)), dtype=bool)
        ko, ks = self._obstacle_pairs, self._self_pairs
        oc, oa, oe = self._obstacle_box
        oe = oe + inflate
        local = np.einsum("kji,nkj->nki", oa, centre[:, a[ko]] - oc)
        gap = np.maximum(np.abs(local) - oe, 0.0)
        maybe[:, ko] = np.einsum("nki,nki->nk", gap, gap) <= self._radius[a[ko]] ** 2
        d = centre[:, a[ks]] - centre[:, b[ks]]
        maybe[:, ks] = np.einsum("nki,nki->nk", d, d) <= (self._radius[a[ks]] + self._radius[b[ks]]
                                                                + inflate) ** 2
        i, k = np.nonzero(maybe)
        if len(i) == 0:
            return maybe
        ka, kb, obst = a[k], b[k], self._b_obstacle[k]
        axes_a = R[i, ka] @ self._local_axes[ka]
        # the other side: an obstacle's box, or a body's box carried by its frame
        where = np.searchsorted(ko, k)
        row = np.minimum(where, len(ko) - 1)
        kb_body = np.where(obst, 0, kb)
        cb = np.where(obst[:, None], oc[row], centre[i, kb_body])
        Ab = np.where(obst[:, None, None], oa[row], R[i, kb_body] @ self._local_axes[kb_body])
        eb = np.where(obst[:, None], oe[row], self._half[kb_body] + inflate)
        maybe[i, k] = boxes_overlap(centre[i, ka], axes_a, self._half[ka], cb, Ab, eb)
        return maybe

    def _collide(self, k: int, R: np.ndarray, p: np.ndarray) -> bool:
        """FCL's boolean test of pair ``k`` with the bodies at poses ``R (B, 3, 3)``, ``p (B, 3)``."""
        a, b = int(self._a[k]), int(self._b[k])
        oa = self._objects[a]
        oa.setTransform(fcl.Transform(R[a], p[a]))
        if self._b_obstacle[k]:
            ob = self._obstacles[b]
        else:
            ob = self._objects[b]
            ob.setTransform(fcl.Transform(R[b], p[b]))
        return fcl.collide(oa, ob, self._request, fcl.CollisionResult()) > 0

    def contact(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``(N,)`` whether some pair penetrates, for body poses ``(R, p)`` of :class:`BodyPoses`."""
        maybe = self.candidates(R, p)
        out = np.zeros(len(R), dtype=bool)
        for i in np.flatnonzero(maybe.any(axis=1)):
            out[i] = any(self._collide(int(k), R[i], p[i]) for k in np.flatnonzero(maybe[i]))
        return out

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        """``(N,)`` whether some pair penetrates at each row of ``Q`` ``(N, 7)``."""
        return self.contact(*self.poses(Q))

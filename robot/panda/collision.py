"""Signed distances between the Panda (with its cup) and the task's obstacles, with Jacobians.

Every robot link is one FCL convex hull of its collision geometry (vertices
taken from pinocchio's collision model, expressed in the link's parent joint
frame); the cup is an FCL cylinder attached to the hand; each obstacle (and
each wall of the open box) is an FCL box. Convex shapes give a signed
distance with a penetration depth (mesh BVHs do not), so the NLP can use one
smooth-ish constraint ``d_k(q) ≥ margin`` per pair.

The distance gradient (math.md §9): for a pair with nearest points ``p_a``
(on body ``a``) and ``p_b``, ``n = (p_a − p_b)/‖p_a − p_b‖`` (flipped when
penetrating, ``d < 0``),

    ∂d/∂q = nᵀ (J_p,a(q, p_a) − J_p,b(q, p_b)),    J_p = J_v − [p − o_j]× J_ω

with ``J_v, J_ω`` the parent joint's Jacobian in the world-aligned frame and
``o_j`` that joint's origin (``J_p,b = 0`` for an obstacle).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import fcl
import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from models.errors import InvalidInputError
from planner.constraints.numeric import NumericCallback

from .model import HAND_FRAME, PandaModel
from .oriented_box import OrientedBox

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["CUP", "CollisionBody", "CollisionCallback", "CollisionWorld", "srdf_disabled_pairs"]

#: Name of the cup body in collision pairs.
CUP = "cup"


@dataclass(frozen=True)
class CollisionBody:
    """One rigid convex body of the robot (a link hull or the cup).

    Attributes:
        name: link name (``"panda_link3"``, ``"panda_hand"``...) or :data:`CUP`.
        joint: parent joint index in the reduced model (0: fixed to the world).
        geometry: the FCL shape, expressed in ``placement``.
        placement: the shape's frame in the parent joint's frame.
        bounds: a box containing the shape, in ``placement`` (the broad phase of
            :class:`robot.panda.batch_collision.BatchCollisionCheck`).
    """

    name: str
    joint: int
    geometry: fcl.CollisionGeometry
    placement: pin.SE3
    bounds: OrientedBox


def srdf_disabled_pairs(srdf_path: str) -> set[frozenset[str]]:
    """The link pairs listed as ``<disable_collisions>`` in an SRDF file."""
    root = ET.parse(srdf_path).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


def _geometry_vertices(geom: object) -> np.ndarray:
    """Vertices ``(N, 3)`` of a coal geometry in its own frame (meshes and boxes)."""
    if hasattr(geom, "halfSide"):
        h = np.asarray(geom.halfSide)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return signs * h
    if hasattr(geom, "vertices"):
        return np.array(geom.vertices(), dtype=float).reshape(-1, 3)
    raise InvalidInputError(f"unsupported collision geometry {type(geom).__name__}")


def _cross_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Row-wise ``a × b`` of ``(N, 3)`` arrays written into ``out`` (``np.cross`` without its axis
    handling and allocations, a visible part of a :meth:`CollisionWorld.distances_and_jacobian` call)."""
    np.subtract(a[:, 1] * b[:, 2], a[:, 2] * b[:, 1], out=out[:, 0])
    np.subtract(a[:, 2] * b[:, 0], a[:, 0] * b[:, 2], out=out[:, 1])
    np.subtract(a[:, 0] * b[:, 1], a[:, 1] * b[:, 0], out=out[:, 2])
    return out


def _convex_hull(points: np.ndarray) -> fcl.Convex:
    """FCL convex hull of ``points`` with outward-oriented triangular faces."""
    hull = ConvexHull(points)
    verts = points[hull.vertices]
    index = {int(j): i for i, j in enumerate(hull.vertices)}
    faces: list[int] = []
    for simplex, eq in zip(hull.simplices, hull.equations):
        tri = [index[int(k)] for k in simplex]
        a, b, c = verts[tri]
        if np.dot(np.cross(b - a, c - a), eq[:3]) < 0:  # orient along the outward normal
            tri = [tri[0], tri[2], tri[1]]
        faces += [3, *tri]
    return fcl.Convex(verts, len(hull.simplices), np.array(faces, dtype=np.int64))


class CollisionWorld:
    """FCL model of the Panda, its cup and a task's obstacles; signed distances per pair.

    Pairs (:attr:`pairs`, in this order):

    * every moving robot body (links 1–7, hand, fingers, cup) × every obstacle
      (the box walls, then the task's other obstacles); ``panda_link0`` is
      fixed on the table, its distances to the obstacles are constant and left out;
    * robot self-collision pairs enabled by the SRDF (not in its
      ``disable_collisions``), minus pairs rigidly attached to the same joint
      (fingers, hand and link 7 after the fingers are locked);
    * the cup against links 0–6 (the links that move relative to the hand).

    Not thread-safe: one world holds one pinocchio ``Data`` and FCL objects
    whose transforms are updated in place; use one world per thread.

    Args:
        panda: the loaded Panda (:func:`robot.panda.load_panda`).
        task: the task giving the cup and the obstacles.
    """

    def __init__(self, panda: PandaModel, task: PandaTask) -> None:
        self.panda = panda
        self.task = task
        self._data = panda.create_data()
        self.bodies: tuple[CollisionBody, ...] = self._robot_bodies() + (self._cup_body(),)
        self.obstacles = task.all_obstacles()
        self._body_objects = [fcl.CollisionObject(b.geometry, fcl.Transform()) for b in self.bodies]
        self._obstacle_objects = [
            fcl.CollisionObject(fcl.Box(*o.size), fcl.Transform(o.rotation, o.position)) for o in self.obstacles
        ]
        self._request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)

        index = {b.name: i for i, b in enumerate(self.bodies)}
        disabled = srdf_disabled_pairs(str(panda.srdf_path))
        pairs: list[tuple[int, int, bool]] = []  # (body a, body-or-obstacle b, b is obstacle)
        for i, body in enumerate(self.bodies):
            if body.joint == 0:
                continue
            pairs += [(i, k, True) for k in range(len(self.obstacles))]
        links = [b for b in self.bodies if b.name != CUP]
        for ia, a in enumerate(links):
            for b in links[ia + 1:]:
                if a.joint == b.joint or frozenset((a.name, b.name)) in disabled:
                    continue
                pairs.append((index[a.name], index[b.name], False))
        cup = index[CUP]
        hand_joint = self.bodies[cup].joint
        for b in links:
            if b.joint < hand_joint:
                pairs.append((cup, index[b.name], False))
        self._pairs = pairs
        #: the bodies each pair moves (a pair's second member is a body unless it is an obstacle)
        self._pair_bodies = [(a,) if obst else (a, b) for a, b, obst in pairs]
        #: parent joints of both sides of every pair (0 for an obstacle: it does not move)
        self._pair_joints = (
            np.array([self.bodies[a].joint for a, _, _ in pairs], dtype=int),
            np.array([0 if obst else self.bodies[b].joint for _, b, obst in pairs], dtype=int),
        )
        self.pairs: tuple[tuple[str, str], ...] = tuple(
            (self.bodies[a].name, self.obstacles[b].name if obst else self.bodies[b].name) for a, b, obst in pairs
        )
        self._cache_q: np.ndarray | None = None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        model = panda.model
        #: per joint, 1 on the velocity columns of the joints that move it (its support), else 0
        self._support_mask = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for s in model.supports[j]:
                if s > 0:
                    idx, nv = model.joints[s].idx_v, model.joints[s].nv
                    self._support_mask[j, idx : idx + nv] = 1.0

    # ------------------------------------------------------------------ construction

    def _robot_bodies(self) -> tuple[CollisionBody, ...]:
        """One convex hull per link: the union of its collision objects, in the joint frame."""
        groups: dict[str, tuple[int, list[np.ndarray]]] = {}
        model = self.panda.model
        for g in self.panda.collision_model.geometryObjects:
            link = model.frames[g.parentFrame].name
            pts = _geometry_vertices(g.geometry)  # pinocchio already applied meshScale to the BVH
            pts = pts @ np.asarray(g.placement.rotation).T + np.asarray(g.placement.translation)
            joint, chunks = groups.setdefault(link, (int(g.parentJoint), []))
            if joint != g.parentJoint:
                raise InvalidInputError(f"collision objects of {link} hang from different joints")
            chunks.append(pts)
        return tuple(
            CollisionBody(name, joint, _convex_hull(pts), pin.SE3.Identity(), OrientedBox.around(pts))
            for name, (joint, chunks) in groups.items()
            for pts in [np.vstack(chunks)]
        )

    def _cup_body(self) -> CollisionBody:
        model = self.panda.model
        hand = model.frames[model.getFrameId(HAND_FRAME)]
        cup = self.task.cup
        shape = fcl.Cylinder(cup.radius, cup.height)  # along its local z = the cup axis, centred
        bounds = OrientedBox(np.zeros(3), np.eye(3), np.array([cup.radius, cup.radius, cup.height / 2]))
        return CollisionBody(CUP, int(hand.parentJoint), shape, hand.placement * cup.placement, bounds)

    # ------------------------------------------------------------------ evaluation

    @property
    def pair_indices(self) -> tuple[tuple[int, int, bool], ...]:
        """``(a, b, b_is_obstacle)`` of every pair, in :attr:`pairs` order: indices into :attr:`bodies`
        and (``b``) :attr:`bodies` or :attr:`obstacles`."""
        return tuple(self._pairs)

    @property
    def n_pairs(self) -> int:
        """Number of distance pairs (length of :meth:`distances`)."""
        return len(self._pairs)

    def _check(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.panda.nq,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"CollisionWorld: q must be {self.panda.nq} finite numbers, got {q.tolist()}")
        return q

    def _place(self, which=None) -> None:
        """Move the FCL bodies (``which``: their indices, default all) to the joint placements stored in
        ``self._data``."""
        for i in range(len(self.bodies)) if which is None else which:
            body = self.bodies[i]
            M = self._data.oMi[body.joint] * body.placement
            self._body_objects[i].setTransform(fcl.Transform(np.asarray(M.rotation), np.asarray(M.translation)))

    def _distance(self, a: int, b: int, obstacle: bool) -> tuple[float, np.ndarray, np.ndarray]:
        other = self._obstacle_objects[b] if obstacle else self._body_objects[b]
        result = fcl.DistanceResult()
        d = fcl.distance(self._body_objects[a], other, self._request, result)
        return float(d), np.asarray(result.nearest_points[0]), np.asarray(result.nearest_points[1])

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distances ``d(q)`` ``(n_pairs,)`` in metres (negative when penetrating).

        Args:
            q: ``(7,)`` configuration.
        """
        q = self._check(q)
        if self._cache_q is not None and np.array_equal(q, self._cache_q):
            return self._cache[0].copy()
        pin.forwardKinematics(self.panda.model, self._data, q)
        self._place()
        return np.array([self._distance(a, b, obst)[0] for a, b, obst in self._pairs])

    def distances_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances and their Jacobian ``∂d/∂q`` (see the module docstring).

        The result for the last ``q`` is cached (IPOPT asks for the
        constraint values and the Jacobian at the same point).

        Args:
            q: ``(7,)`` configuration.

        Returns:
            ``(d (n_pairs,), J (n_pairs, 7))``. A row is zero when the two
            nearest points coincide (exact touching: no defined normal).
        """
        q = self._check(q)
        if self._cache_q is not None and np.array_equal(q, self._cache_q):
            return self._cache[0].copy(), self._cache[1].copy()
        d, J = self._distances_and_jacobian(q, np.arange(len(self._pairs)))
        self._cache_q, self._cache = q.copy(), (d, J)
        return d.copy(), J.copy()

    def pair_distances_and_jacobian(self, q: np.ndarray, pairs) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`distances_and_jacobian` of the pairs ``pairs`` (indices into :attr:`pairs`) only.

        Args:
            q: ``(7,)`` configuration.
            pairs: ``(m,)`` pair indices.

        Returns:
            ``(d (m,), J (m, 7))``, the rows of the full result.
        """
        q = self._check(q)
        pairs = np.asarray(pairs, dtype=int).reshape(-1)
        if np.any((pairs < 0) | (pairs >= len(self._pairs))):
            raise InvalidInputError(f"pair indices must lie in [0, {len(self._pairs)}), got {pairs.tolist()}")
        return self._distances_and_jacobian(q, pairs)

    def _distances_and_jacobian(self, q: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, d, J = self.batch_pair_distances_and_jacobian(q[None], [np.asarray(pairs, dtype=int)])
        return d, J

    def _rows_times_jacobian(self, rows: np.ndarray, J: list, counts: np.ndarray) -> np.ndarray:
        """``(M, 7)``: each configuration's block of ``rows`` ``(M, 6)`` times its Jacobian ``J[i]`` ``(6, 7)``,
        one matrix product per configuration (the same product, and so the same rounding, as one call)."""
        out = np.empty((len(rows), self.panda.model.nv))
        r = 0
        for i, c in enumerate(counts):
            if c:
                out[r : r + c] = rows[r : r + c] @ J[i]
                r += c
        return out

    def batch_pair_distances_and_jacobian(self, Q: np.ndarray, pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`pair_distances_and_jacobian` of many configurations at once, each with its own pairs.

        Args:
            Q: ``(N, 7)`` finite configurations (not checked: the callers' own arrays).
            pairs: per row of ``Q``, its pair indices (validated by the callers).

        Returns:
            ``(row (M,), d (M,), J (M, 7))``: every asked (configuration, pair), row by row in the order
            asked, with the configuration's row index. FCL's distances are one call per pair; the
            normals and Jacobian rows are computed once for the whole batch.
        """
        model, data = self.panda.model, self._data
        counts = np.array([len(p) for p in pairs], dtype=int)
        m = int(counts.sum())
        row = np.repeat(np.arange(len(pairs)), counts)
        flat = np.concatenate(pairs).astype(int) if m else np.zeros(0, dtype=int)
        d, pa, pb = np.empty(m), np.empty((m, 3)), np.empty((m, 3))
        J: list = [None] * len(pairs)  # per configuration, its world-aligned joint Jacobians (pinocchio's array)
        r = 0
        for i, (q, p) in enumerate(zip(Q, pairs)):
            if len(p) == 0:
                continue
            pin.computeJointJacobians(model, data, q)  # also runs forward kinematics
            self._place({i for k in p for i in self._pair_bodies[k]})  # only the bodies these pairs touch
            J[i] = data.J.copy(order="F")  # data.J is a view of pinocchio's own matrix (column-major)
            for k in p:
                d[r], pa[r], pb[r] = self._distance(*self._pairs[k])
                r += 1
        diff = pa - pb
        norm = np.sqrt(np.add.reduce(diff * diff, axis=1))  # np.linalg.norm(diff, axis=1), without its dispatch
        defined = norm >= 1e-12
        if defined.all():
            n = diff / norm[:, None]
        else:
            n = np.where(defined[:, None], diff / np.where(defined, norm, 1.0)[:, None], 0.0)
        n[d < 0] *= -1.0
        # nᵀ J_p(p) = nᵀ J_v + nᵀ (J_ω × (p − o_j)) = [n, (p − o_j) × n]ᵀ J_j with J_j the
        # world-aligned Jacobian of joint j. In pinocchio's WORLD convention (linear part
        # at the world origin, data.J after computeJointJacobians) the same row is
        # [n, p × n]ᵀ data.J restricted to the columns of j's support (zero for the world, j = 0).
        # The arrays are filled in place and the products taken for the whole batch: per call, numpy's
        # overhead on 1–4 pairs (hstack, column_stack, then the small products) was most of the time.
        ja, jb = self._pair_joints[0][flat], self._pair_joints[1][flat]
        rows = np.empty((m, 6))
        rows[:, :3] = n
        _cross_into(pa, n, rows[:, 3:])
        rows_a = self._rows_times_jacobian(rows, J, counts)
        _cross_into(pb, n, rows[:, 3:])
        rows_b = self._rows_times_jacobian(rows, J, counts)
        return row, d, rows_a * self._support_mask[ja] - rows_b * self._support_mask[jb]

    def min_distance(self, q: np.ndarray) -> float:
        """Smallest signed distance over all pairs (m)."""
        return float(np.min(self.distances(q)))

    def closest_pair(self, q: np.ndarray) -> tuple[str, str, float]:
        """``(body, other, distance)`` of the pair with the smallest signed distance."""
        d = self.distances(q)
        k = int(np.argmin(d))
        return self.pairs[k][0], self.pairs[k][1], float(d[k])

    def is_collision_free(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """Every pair at least ``margin`` apart (exact FCL distances of the convex bodies).

        Independent of any optimiser: a direct geometric check, usable to
        verify a query or a start.
        """
        return bool(np.all(self.distances(q) >= margin))


class CollisionCallback(NumericCallback):
    """CasADi function ``q (7) -> d (n_pairs)``: the signed distances of a :class:`CollisionWorld`.

    Use it as an NLP constraint ``d(q) ≥ margin`` (one row per pair). It
    provides a first-order Jacobian (:meth:`CollisionWorld.distances_and_jacobian`,
    one FCL pass for both) but no Hessian: an NLP containing it must be solved
    with ``{"ipopt.hessian_approximation": "limited-memory"}``.

    Keep a Python reference to this object for as long as any CasADi
    function or solver uses it (CasADi does not own it); the Jacobian
    callback it creates is kept on :attr:`jacobian_callback`. Not
    thread-safe (it shares the world's FCL objects).

    Args:
        world: the collision world.
        name: CasADi function name.
    """

    def __init__(self, world: CollisionWorld, name: str = "collision_distances") -> None:
        self.world = world
        super().__init__(
            name, world.panda.nq, world.n_pairs, fun_and_jac=world.distances_and_jacobian, opts={"enable_fd": False}
        )

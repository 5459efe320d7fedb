"""Collision references for the Panda tests that share no code with ``robot.panda.collision``.

* :class:`CoalReference`: signed distances from pinocchio's own collision model,
  placed by ``pinocchio.updateGeometryPlacements`` and measured by coal (hpp-fcl):
  each link mesh as coal's own convex hull (qhull inside coal), each finger as its
  four boxes, the cup as a coal cylinder at ``task.cup_pose``, each obstacle as a
  coal box. ``CollisionWorld`` instead builds one scipy hull per link from the
  vertices, places it with its own joint-frame products and measures with
  python-fcl.
* :func:`mujoco_contact_distances`: MuJoCo's contact distances of the scene with
  every geom margin set to the clearance, so contacts closer than it are reported
  with their distance (not only penetrations).

Where both sides of a pair are single convex shapes the reference is the same
quantity as ``CollisionWorld.distances`` (two-sided check). A finger is its four
boxes here and their union's hull in ``CollisionWorld``, so the reference is an
upper bound there (one-sided check).
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from robot.panda.collision import CUP

#: measured: |CollisionWorld - CoalReference| <= 5.8e-5 m over the 2,460 single-shape pairs
#: (obstacle and self pairs) of 30 random configurations, median ~1e-11, penetrations
#: included (test_panda_collision.py); bound with a factor 3.5.
TWO_SIDED_TOL = 2e-4
#: measured over the 300 configurations of test_panda_scene.py: |MuJoCo - FCL| <= 3.3e-4 m over 289 contact
#: pairs (median ~1e-8; the largest at penetrations of several cm, 9.2e-5 inside [0, 1 cm));
#: bound with a factor 3. A bias of the FCL distances by -3 mm fails it.
MARGIN_TOL = 1e-3


class CoalReference:
    """Signed distances per ``CollisionWorld`` pair from pinocchio's geometry and coal."""

    def __init__(self, panda, task):
        self.panda, self.task = panda, task
        self.model = panda.collision_model
        self.data = panda.create_data()
        self.gdata = panda.create_collision_data()
        self.shapes: dict[str, list[tuple[int, object]]] = {}
        for i, g in enumerate(self.model.geometryObjects):
            link = panda.model.frames[g.parentFrame].name
            geom = g.geometry
            if isinstance(geom, coal.BVHModelBase):
                geom.buildConvexHull(True, "Qt")
                geom = geom.convex
            self.shapes.setdefault(link, []).append((i, geom))
        self.boxes = {o.name: (coal.Box(*o.size), coal.Transform3s(np.asarray(o.rotation), np.asarray(o.position)))
                      for o in task.all_obstacles()}
        self.cup = coal.Cylinder(task.cup.radius, task.cup.height)
        self.request = coal.DistanceRequest()

    def single_shape(self, name: str) -> bool:
        return name == CUP or name in self.boxes or len(self.shapes[name]) == 1

    def _placed(self, name: str, q) -> list[tuple[object, coal.Transform3s]]:
        if name in self.boxes:
            return [self.boxes[name]]
        if name == CUP:
            p, R = self.task.cup_pose(q)
            return [(self.cup, coal.Transform3s(np.asarray(R), np.asarray(p)))]
        return [(geom, coal.Transform3s(self.gdata.oMg[i].rotation, self.gdata.oMg[i].translation))
                for i, geom in self.shapes[name]]

    def distances(self, q, pairs) -> np.ndarray:
        """Signed distance of every ``(a, b)`` in ``pairs`` (min over each side's shapes)."""
        q = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.panda.model, self.data, q)
        pin.updateGeometryPlacements(self.panda.model, self.data, self.model, self.gdata)
        out = []
        for a, b in pairs:
            best = np.inf
            for ga, ta in self._placed(a, q):
                for gb, tb in self._placed(b, q):
                    best = min(best, coal.distance(ga, ta, gb, tb, self.request, coal.DistanceResult()))
            out.append(best)
        return np.array(out)

    def min_distance(self, q, pairs) -> float:
        return float(self.distances(q, pairs).min())


def mujoco_contact_distances(model, data, q, margin: float) -> dict[frozenset, float]:
    """``{frozenset((body, body-or-obstacle geom)): smallest contact distance}`` of MuJoCo at ``q``.

    Sets every geom margin of ``model`` to ``margin`` (so contacts closer than it are
    generated), runs ``mj_forward`` and keys each contact by its bodies' names
    (an obstacle keeps its geom name, as in ``CollisionWorld.pairs``).
    """
    import mujoco

    model.geom_margin[:] = margin
    data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    out: dict[tuple[str, str], float] = {}
    for i in range(data.ncon):
        c = data.contact[i]
        names = []
        for g in (c.geom1, c.geom2):
            body = model.body(model.geom_bodyid[g]).name
            names.append(model.geom(g).name if body == "world" else body)
        key = frozenset(names)
        out[key] = min(out.get(key, np.inf), float(c.dist))
    return out

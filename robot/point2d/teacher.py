"""The simulated teacher of the 2D task: a shortest path tracked in MuJoCo.

The teacher plans the shortest path from the start to the goal around the
obstacles inflated by a margin ``m`` (:class:`VisibilityPlanner`), then tracks
it in the MuJoCo scene with a velocity command (:class:`PathTracker`),
recording ``(x_t, u_t)`` every control period ``dt``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import dijkstra

from models.errors import InfeasibleError, InvalidInputError
from robot.demonstration import Demonstration
from robot.errors import DemonstrationError, TaskError
from robot.point2d.geometry import Rectangle
from robot.point2d.scene import POINT_RADIUS, actuation_noise, scene_for
from robot.point2d.task import Point2DTask

__all__ = ["VisibilityPlanner", "PathTracker", "PointTeacher"]


def _segments_blocked(p: np.ndarray, q: np.ndarray, boxes: list[Rectangle]) -> np.ndarray:
    r"""Which segments ``[p_k, q_k]`` cross the interior of some box.

    Slab test: with :math:`d = q - p`, the segment is inside the open box
    :math:`|x - c| < h` for :math:`t \in (t_\mathrm{in}, t_\mathrm{out})`, where
    :math:`t_\mathrm{in} = \max(0, \max_i \min(t^-_i, t^+_i))`,
    :math:`t_\mathrm{out} = \min(1, \min_i \max(t^-_i, t^+_i))` and
    :math:`t^\pm_i = (c_i \pm h_i - p_i) / d_i`. It is blocked when
    :math:`t_\mathrm{out} - t_\mathrm{in} > 0`; touching a face or a corner is allowed.

    Args:
        p: ``(M, 2)`` segment starts.
        q: ``(M, 2)`` segment ends.
        boxes: the boxes.

    Returns:
        ``(M,)`` boolean mask.
    """
    blocked = np.zeros(len(p), dtype=bool)
    d = q - p
    for box in boxes:
        lo = np.asarray(box.center) - np.asarray(box.half_size)
        hi = np.asarray(box.center) + np.asarray(box.half_size)
        t_in = np.zeros(len(p))
        t_out = np.ones(len(p))
        for i in range(2):
            moving = np.abs(d[:, i]) > 1e-12
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (lo[i] - p[:, i]) / d[:, i]
                t2 = (hi[i] - p[:, i]) / d[:, i]
            inside = (p[:, i] > lo[i]) & (p[:, i] < hi[i])
            a = np.where(moving, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
            b = np.where(moving, np.maximum(t1, t2), np.where(inside, np.inf, -np.inf))
            t_in = np.maximum(t_in, a)
            t_out = np.minimum(t_out, b)
        length = np.linalg.norm(d, axis=1)
        blocked |= (t_out - t_in) * np.maximum(length, 1e-12) > 1e-9
    return blocked


class VisibilityPlanner:
    r"""Shortest collision-free path to the goal around obstacles inflated by ``margin``.

    Among polygonal obstacles a shortest path is a polyline that bends only at
    obstacle vertices, so the visibility graph over the corners of the inflated
    rectangles (pushed out by a tiny :math:`\epsilon`) plus the start and the
    goal, searched with Dijkstra, gives the exact shortest path in the free set
    :math:`\{x \in \mathrm{region} : \mathrm{box\ distance}(x, O_j) \ge m\ \forall j\}`.
    Corners outside the region are dropped (the region is convex, so a path
    never bends on its boundary). Distances to the goal from every corner are
    computed once; a query then only checks which corners the start sees.

    Args:
        task: the task.
        margin: inflation ``m >= 0`` of every obstacle.
    """

    def __init__(self, task: Point2DTask, margin: float) -> None:
        if not (math.isfinite(margin) and margin >= 0):
            raise InvalidInputError(f"margin must be finite and >= 0, got {margin!r}")
        self.task = task
        self.margin = float(margin)
        diag = float(np.linalg.norm(task.high - task.low))
        self.eps = 1e-6 * diag
        self.boxes = [o.inflated(self.margin) for o in task.obstacles]
        corners = np.concatenate(
            [o.inflated(self.margin + self.eps).corners() for o in task.obstacles]
        ) if task.obstacles else np.zeros((0, 2))
        keep = task.region.contains(corners) & self._outside_inflated(corners)
        self.nodes = np.concatenate([corners[keep], task.goal_position[None]])
        self.goal_index = len(self.nodes) - 1

        n = len(self.nodes)
        i, j = np.triu_indices(n, k=1)
        free = ~_segments_blocked(self.nodes[i], self.nodes[j], self.boxes)
        weights = np.zeros((n, n))
        lengths = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
        weights[i[free], j[free]] = lengths[free]
        weights[j[free], i[free]] = lengths[free]
        dist, pred = dijkstra(weights, directed=False, indices=self.goal_index,
                              return_predecessors=True)
        self.cost_to_goal = dist  # (n,), inf when a node cannot reach the goal
        self._next = pred  # next node towards the goal (goal's own entry is -9999)

    def _outside_inflated(self, x: np.ndarray) -> np.ndarray:
        if not self.task.obstacles:
            return np.ones(len(x), dtype=bool)
        return self.task.signed_distance(x).min(axis=1) > self.margin

    def _visible_costs(self, start: np.ndarray) -> np.ndarray:
        """``(n,)`` cost of going straight to each node and then to the goal."""
        s = np.broadcast_to(start, self.nodes.shape)
        free = ~_segments_blocked(s, self.nodes, self.boxes)
        cost = np.linalg.norm(self.nodes - start, axis=1) + self.cost_to_goal
        return np.where(free, cost, np.inf)

    def has_path(self, start: np.ndarray) -> bool:
        """Whether a path exists from ``start``, which must itself keep the margin."""
        start = np.asarray(start, dtype=float)
        p = start[None]
        if not (self.task.region.contains(p)[0] and self._outside_inflated(p)[0]):
            return False
        return bool(np.isfinite(self._visible_costs(start)).any())

    def plan(self, start: np.ndarray) -> np.ndarray:
        """The shortest path from ``start`` to the goal.

        A start that is free but closer than ``margin`` to an obstacle first
        leaves the inflated box straight through its nearest face.

        Args:
            start: ``(2,)`` start, inside the region and not inside an obstacle.

        Returns:
            ``(K, 2)`` waypoints, the first being ``start`` and the last the goal.

        Raises:
            InfeasibleError: the start is outside the region or inside an
                obstacle, or no path exists.
        """
        start = np.asarray(start, dtype=float).reshape(2)
        prefix = [start]
        if not self._outside_inflated(start[None])[0]:
            start = self._escape(start)
            prefix.append(start)
        cost = self._visible_costs(start)
        k = int(np.argmin(cost))
        if not np.isfinite(cost[k]):
            raise InfeasibleError(
                f"no collision-free path from {start.tolist()} to the goal "
                f"{list(self.task.goal)} with obstacles inflated by {self.margin}"
            )
        path = list(prefix)
        while k >= 0:
            path.append(self.nodes[k])
            if k == self.goal_index:
                break
            k = int(self._next[k])
        return np.array(path)

    def _escape(self, x: np.ndarray) -> np.ndarray:
        """Move ``x`` out of the inflated boxes along a face normal of its nearest box."""
        sd = self.task.signed_distance(x[None])[0]
        box = self.boxes[int(np.argmin(sd))]
        lo = np.asarray(box.center) - np.asarray(box.half_size) - self.eps
        hi = np.asarray(box.center) + np.asarray(box.half_size) + self.eps
        candidates = []
        for i in range(2):
            for face in (lo[i], hi[i]):
                y = x.copy()
                y[i] = face
                candidates.append(y)
        candidates.sort(key=lambda y: float(np.linalg.norm(y - x)))
        real = list(self.task.obstacles)
        for y in candidates:
            ok = (self.task.region.contains(y[None])[0] and self._outside_inflated(y[None])[0]
                  and not _segments_blocked(x[None], y[None], real)[0])
            if ok:
                return y
        raise InfeasibleError(
            f"start {x.tolist()} is within the margin {self.margin} of an obstacle "
            "and cannot leave it along a face normal"
        )


class PathTracker:
    r"""Carrot-following velocity command along a polyline.

    With :math:`s^*` the arc length of the projection :math:`\pi(x)` of the
    state on the path (progress is monotone), the carrot is the point at arc
    length :math:`\min(s^* + \ell, L)` and the command is

    .. math::
        u = v \min\!\Big(1, \frac{r}{R}\Big) \frac{c - x}{\lVert c - x \rVert},
        \qquad r = L - s^* + \lVert x - \pi(x) \rVert,

    i.e. cruise speed ``v``, slowing down linearly inside the approach radius
    ``R`` of the end of the path.

    Args:
        waypoints: ``(K, 2)`` polyline, ``K >= 2``.
        speed: cruise speed ``v``.
        lookahead: carrot distance ``l``.
        approach_radius: ``R``.
    """

    def __init__(self, waypoints: np.ndarray, speed: float, lookahead: float,
                 approach_radius: float) -> None:
        self.w = np.asarray(waypoints, dtype=float)
        seg = np.diff(self.w, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length = float(self.cum[-1])
        self.speed, self.lookahead, self.approach_radius = speed, lookahead, approach_radius
        self.segment = 0

    def _point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        k = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.seg_len) - 1)
        if self.seg_len[k] == 0:
            return self.w[k + 1].copy()
        return self.w[k] + (s - self.cum[k]) / self.seg_len[k] * (self.w[k + 1] - self.w[k])

    def _project(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        best = (np.inf, 0.0, self.w[-1], self.segment)
        for k in range(self.segment, min(self.segment + 2, len(self.seg_len))):
            a, b, ln = self.w[k], self.w[k + 1], self.seg_len[k]
            t = 0.0 if ln == 0 else float(np.clip(np.dot(x - a, b - a) / ln**2, 0.0, 1.0))
            p = a + t * (b - a)
            d = float(np.linalg.norm(x - p))
            if d < best[0] - 1e-12:
                best = (d, self.cum[k] + t * ln, p, k)
        self.segment = best[3]
        return best[1], best[2]

    def command(self, x: np.ndarray) -> np.ndarray:
        """The velocity command ``(2,)`` at state ``x``."""
        s, p = self._project(x)
        carrot = self._point_at(s + self.lookahead)
        to = carrot - x
        dist = float(np.linalg.norm(to))
        if dist < 1e-12:
            return np.zeros(2)
        r = self.length - s + float(np.linalg.norm(x - p))
        return self.speed * min(1.0, r / self.approach_radius) * to / dist


class PointTeacher:
    """Demonstrates the 2D task from any feasible start.

    Args:
        task: the task.
        margin: obstacle inflation of the planner (default ``task.teacher.margin``).
        noise: std of the Gaussian noise added to each velocity command
            (default ``task.teacher.noise``), so demonstrations carry
            aleatoric variation; the tracker corrects the resulting drift.
        seed: seed of the noise generator; the same seed gives the same
            sequence of demonstrations.
        settle_steps: steps recorded after the goal tolerance is first met.
    """

    def __init__(self, task: Point2DTask, margin: float | None = None,
                 noise: float | None = None, seed: int | None = None,
                 settle_steps: int = 3) -> None:
        if not isinstance(task, Point2DTask):
            raise InvalidInputError(f"PointTeacher needs a Point2DTask, got {type(task).__name__}")
        self.task = task
        self.margin = task.teacher.margin if margin is None else float(margin)
        self.noise = task.teacher.noise if noise is None else float(noise)
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise InvalidInputError(f"noise must be finite and >= 0, got {noise!r}")
        if settle_steps < 0:
            raise InvalidInputError(f"settle_steps must be >= 0, got {settle_steps}")
        self.settle_steps = int(settle_steps)
        self.planner = VisibilityPlanner(task, self.margin)
        self.scene = scene_for(task)
        self.rng = np.random.default_rng(seed)

    def plan(self, start: np.ndarray) -> np.ndarray:
        """The ``(K, 2)`` waypoints the teacher would track from ``start``."""
        return self.planner.plan(self._check_start(start))

    def _check_start(self, start: np.ndarray) -> np.ndarray:
        x = np.asarray(start, dtype=float)
        if x.shape != (2,) or not np.all(np.isfinite(x)):
            raise InvalidInputError(f"start must be a finite (2,) point, got {start!r}")
        task = self.task
        if not task.region.contains(x[None])[0]:
            raise InfeasibleError(
                f"start {x.tolist()} is outside the region [{list(task.region.low)}, "
                f"{list(task.region.high)}]")
        if task.obstacles:
            sd = task.signed_distance(x)
            j = int(np.argmin(sd))
            if sd[j] <= POINT_RADIUS:
                where = "inside" if sd[j] < 0 else "in contact with"
                raise InfeasibleError(
                    f"start {x.tolist()} is {where} obstacles[{j}] (signed distance "
                    f"{sd[j]:.4g} <= point radius {POINT_RADIUS})")
        return x

    def demonstrate(self, start: np.ndarray) -> Demonstration:
        """Plan from ``start``, track the path in MuJoCo and record ``(x_t, u_t)``.

        Raises:
            InvalidInputError: ``start`` is not a finite (2,) point.
            InfeasibleError: the start is outside the region, in collision,
                or no path to the goal exists.
            DemonstrationError: MuJoCo reported a contact with an obstacle,
                or the goal was not reached in time.
        """
        x0 = self._check_start(start)
        path = self.planner.plan(x0)
        task, scene = self.task, self.scene
        speed = task.teacher.speed
        tracker = PathTracker(path, speed, lookahead=speed * task.dt,
                              approach_radius=task.teacher.approach_radius)
        limit = scene.ctrl_limit
        max_steps = min(math.ceil((3.0 * tracker.length / speed + 5.0) / task.dt),
                        math.ceil(task.teacher.max_time / task.dt))

        data = scene.make_data(x0)
        x = data.qpos.copy()
        realised = actuation_noise(task, x0, max_steps)  # the simulated world's own noise, not the teacher's
        states, actions = [], []
        settled = -1
        for t in range(max_steps):
            if settled < 0 and task.reached(x):
                settled = 0
            if settled > self.settle_steps:
                break
            if settled >= 0:
                settled += 1
            u = tracker.command(x)
            if self.noise > 0:
                u = u + self.noise * self.rng.standard_normal(2)
            u = np.clip(u, -limit, limit)
            states.append(x)
            actions.append(u)
            x, contact = scene.step(data, u, None if realised is None else realised[t])
            if contact:
                raise DemonstrationError(
                    f"teacher demonstration from {x0.tolist()} touched an obstacle in MuJoCo "
                    f"at t = {(t + 1) * task.dt:.2f} s, x = {x.tolist()}")
        else:
            raise DemonstrationError(
                f"teacher demonstration from {x0.tolist()} did not reach the goal within "
                f"{max_steps * task.dt:.1f} s (final distance {task.distance_to_goal(x):.3g})")

        states_arr = np.array(states)
        return Demonstration(
            states=states_arr,
            actions=np.array(actions),
            start=x0,
            dt=task.dt,
            reached=bool(task.reached(x)),
            info={
                "teacher": "point2d",
                "waypoints": path.tolist(),
                "path_length": tracker.length,
                "final_state": x.tolist(),
                "final_distance": float(task.distance_to_goal(x)),
                "min_clearance": float(np.min(task.clearance(np.vstack([states_arr, x])))),
                "margin": self.margin,
                "noise": self.noise,
                "speed": speed,
            },
        )


def validate_task(task: Point2DTask) -> None:
    """Load-time checks that need the teacher's planner (the registry's ``validate`` hook).

    From every start of ``[demonstrations]`` a path to the goal must exist keeping
    ``teacher.margin``, and at ``teacher.speed`` it must take no longer than
    ``teacher.max_time`` (``path length / speed``, a lower bound of the demonstration's duration).
    A task without starts (recorded demonstrations only) has nothing to check.

    Raises:
        TaskError: naming the source and the start.
    """
    if not task.demonstration_starts:
        return

    planner = VisibilityPlanner(task, task.teacher.margin)
    for i, start in enumerate(task.starts):
        key = f"demonstrations.starts[{i}] = {start.tolist()}"
        if not planner.has_path(start):
            raise TaskError(f"{task.source}: {key}: no path to the goal keeps teacher.margin = {task.teacher.margin}")
        path = planner.plan(start)
        length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        if length / task.teacher.speed > task.teacher.max_time:
            raise TaskError(
                f"{task.source}: {key}: the path to the goal ({length:.3g}) takes {length / task.teacher.speed:.3g} s "
                f"at teacher.speed = {task.teacher.speed}, more than teacher.max_time = {task.teacher.max_time} s")

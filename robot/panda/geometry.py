"""The Panda task's shapes: solid boxes, the open box receiving the cup, the cup and its target.

All are frozen dataclasses over read-only numpy arrays, in metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from robot.tasks.geometry import box_signed_distance

__all__ = ["SIDES", "BoxObstacle", "CupSpec", "CupTarget", "OpenBox", "frozen_array", "rot_z"]

#: The six faces of a box in its local frame, and the name of the wall closing each.
SIDES: dict[str, str] = {
    "+x": "box_side+x",
    "-x": "box_side-x",
    "+y": "box_side+y",
    "-y": "box_side-y",
    "+z": "box_top",
    "-z": "box_bottom",
}
_SIDE_AXIS = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0), "-z": (2, -1.0)}


def frozen_array(a: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(a, dtype=float).reshape(shape)
    arr.setflags(write=False)
    return arr


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class BoxObstacle:
    """A solid box ``{p : |Rᵀ(p − c)|ᵢ ≤ sᵢ/2}`` rotated by ``yaw`` about the world z-axis.

    Attributes:
        name: unique name (used in collision pairs, MuJoCo geoms, messages).
        position: ``c``, the centre in the world frame (m).
        size: ``s``, full extents along the box's local axes (m).
        yaw: rotation about world z (rad).
    """

    name: str
    position: np.ndarray
    size: np.ndarray
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", frozen_array(self.position, (3,)))
        object.__setattr__(self, "size", frozen_array(self.size, (3,)))
        object.__setattr__(self, "yaw", float(self.yaw))

    @property
    def rotation(self) -> np.ndarray:
        """``(3, 3)`` world rotation ``R = R_z(yaw)``."""
        return rot_z(self.yaw)

    @property
    def placement(self) -> pin.SE3:
        """The box frame in the world as a pinocchio ``SE3``."""
        return pin.SE3(self.rotation, self.position.copy())

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact Euclidean signed distance of ``(N, 3)`` points (negative inside), ``(N,)`` (:func:`~robot.tasks.geometry.box_signed_distance` in the box frame)."""
        local = (np.atleast_2d(points) - self.position) @ self.rotation
        return box_signed_distance(local, np.zeros((1, 3)), (self.size / 2)[None])[:, 0]


@dataclass(frozen=True, eq=False)
class OpenBox:
    """A hollow box: a cavity surrounded by wall plates, some faces left open.

    Attributes:
        position: centre of the inner cavity, world frame (m).
        yaw: rotation about world z (rad).
        inner_size: cavity extents ``(a, b, c)`` along local x, y, z (m).
        wall_thickness: ``t`` (m).
        open_sides: faces without a wall, a subset of :data:`SIDES`.
    """

    position: np.ndarray
    yaw: float
    inner_size: np.ndarray
    wall_thickness: float
    open_sides: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", frozen_array(self.position, (3,)))
        object.__setattr__(self, "inner_size", frozen_array(self.inner_size, (3,)))
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "open_sides", tuple(self.open_sides))

    @property
    def rotation(self) -> np.ndarray:
        """``(3, 3)`` world rotation of the box frame."""
        return rot_z(self.yaw)

    def walls(self) -> tuple[BoxObstacle, ...]:
        """The closed faces as separate plates named by :data:`SIDES`.

        A wall on local axis ``k`` sits at ``±(inner_k + t)/2`` and spans the
        cavity on the other axes; top and bottom plates also cover the side
        walls' thickness, so closed edges have no gap.
        """
        t = self.wall_thickness
        inner = self.inner_size
        out = []
        for side, name in SIDES.items():
            if side in self.open_sides:
                continue
            axis, sign = _SIDE_AXIS[side]
            size = inner.copy()
            size[axis] = t
            if axis == 2:
                size[:2] += 2 * t
            offset = np.zeros(3)
            offset[axis] = sign * (inner[axis] + t) / 2
            out.append(BoxObstacle(name, self.position + self.rotation @ offset, size, self.yaw))
        return tuple(out)

    def outward_normal(self, side: str) -> np.ndarray:
        """``(3,)`` world direction leaving the cavity through face ``side``."""
        axis, sign = _SIDE_AXIS[side]
        return sign * self.rotation[:, axis]

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` expressed in the box frame (origin at the cavity centre)."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation


@dataclass(frozen=True, eq=False)
class CupSpec:
    """A cylindrical cup held rigidly by the hand.

    The cup frame has its origin at the cup's centre, its z-axis along the
    cup's axis (bottom to top) and its x-axis along ``forward``; both are
    given in the hand frame, so the cup frame in the hand is
    ``ʰM_c = (R = [forward, axis × forward, axis], offset)``.

    Attributes:
        radius, height: cylinder dimensions (m).
        offset: ``(3,)`` cup centre in the hand frame (m).
        axis: ``(3,)`` unit cup axis in the hand frame.
        forward: ``(3,)`` unit vector orthogonal to ``axis``, in the hand frame.
    """

    radius: float
    height: float
    offset: np.ndarray
    axis: np.ndarray
    forward: np.ndarray

    def __post_init__(self) -> None:
        for name in ("offset", "axis", "forward"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), (3,)))

    @property
    def rotation(self) -> np.ndarray:
        """``(3, 3)`` rotation of the cup frame in the hand frame."""
        return np.column_stack([self.forward, np.cross(self.axis, self.forward), self.axis])

    @property
    def placement(self) -> pin.SE3:
        """``ʰM_c``, the cup frame in the hand frame."""
        return pin.SE3(self.rotation, self.offset.copy())


@dataclass(frozen=True, eq=False)
class CupTarget:
    """Where the cup must end: its centre, and the heading used for a goal configuration.

    Attributes:
        position: ``(3,)`` cup centre at the goal, world frame (m).
        yaw: heading of the cup frame's x-axis at the goal (rad); the goal
            condition does not check it.
        configuration: an optional ``(7,)`` goal configuration that places the
            cup at ``position`` (checked at load time), or ``None``.
    """

    position: np.ndarray
    yaw: float = 0.0
    configuration: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", frozen_array(self.position, (3,)))
        object.__setattr__(self, "yaw", float(self.yaw))
        if self.configuration is not None:
            object.__setattr__(self, "configuration", frozen_array(self.configuration, (7,)))

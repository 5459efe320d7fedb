"""The Franka Panda arm: reduced pinocchio model (7 DoF, fingers locked) and its collision geometry.

The URDF/SRDF and the collision meshes come from the ``example-robot-data``
distribution, found offline through the installed package's metadata (no
network, no ROS). The two finger joints are locked at :data:`FINGER_OPENING`
with :func:`pinocchio.buildReducedModel`, so ``q`` is the 7 arm joints.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from models.errors import ActiveBGMMError

__all__ = [
    "ARM_JOINTS",
    "FINGER_OPENING",
    "HAND_FRAME",
    "PandaModel",
    "PandaNotFoundError",
    "find_panda_description",
    "load_panda",
]

#: Names of the 7 actuated arm joints, in the order of ``q``.
ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Opening of each finger (m) at which both finger joints are locked (fully open).
FINGER_OPENING: float = 0.04
#: Frame of the hand (the cup is attached to it with a task-defined offset).
HAND_FRAME: str = "panda_hand"

_DESCRIPTION = "robots/panda_description"
_URDF = f"{_DESCRIPTION}/urdf/panda.urdf"
_SRDF = f"{_DESCRIPTION}/srdf/panda.srdf"


class PandaNotFoundError(ActiveBGMMError, ImportError):
    """The ``example-robot-data`` distribution (URDF, SRDF, meshes) is not installed."""


@dataclass(frozen=True)
class PandaModel:
    """The reduced Panda model and everything derived from the robot description alone.

    Attributes:
        model: reduced pinocchio model, ``nq = nv = 7`` (fingers locked).
        collision_model: reduced collision ``GeometryModel`` (mesh BVHs and
            finger boxes), each object attached to one of the 7 arm joints
            (or the universe for ``panda_link0``).
        hand_frame_id: index of :data:`HAND_FRAME` in ``model.frames``.
        lower, upper: ``(7,)`` joint position limits (rad), read-only.
        velocity_limit: ``(7,)`` joint velocity limits (rad/s), read-only.
        urdf_path, srdf_path: the description files used.
        package_dir: folder *containing* ``example-robot-data`` (resolves the
            URDF's ``package://example-robot-data/...`` mesh paths).
    """

    model: pin.Model
    collision_model: pin.GeometryModel
    hand_frame_id: int
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    urdf_path: Path
    srdf_path: Path
    package_dir: Path

    @property
    def nq(self) -> int:
        """Number of configuration variables (7)."""
        return int(self.model.nq)

    def create_data(self) -> pin.Data:
        """A fresh ``pinocchio.Data`` for :attr:`model` (one per thread / user)."""
        return self.model.createData()

    def create_collision_data(self) -> pin.GeometryData:
        """A fresh ``pinocchio.GeometryData`` for :attr:`collision_model`."""
        return pin.GeometryData(self.collision_model)

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises :class:`KeyError` naming it if absent."""
        if not self.model.existFrame(name):
            raise KeyError(f"frame {name!r} is not in the Panda model")
        return int(self.model.getFrameId(name))

    def neutral(self) -> np.ndarray:
        """The SRDF ``default`` arm posture (a comfortable, collision-free configuration)."""
        return np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


def find_panda_description() -> tuple[Path, Path, Path]:
    """Locate the Panda URDF and SRDF shipped with ``example-robot-data``.

    Returns:
        ``(urdf_path, srdf_path, package_dir)`` where ``package_dir`` is the
        folder holding ``example-robot-data/`` (pass it as pinocchio's
        ``package_dirs``).

    Raises:
        PandaNotFoundError: the distribution or its Panda files are missing.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise PandaNotFoundError(
            "the Panda description needs the 'example-robot-data' package "
            "(pip install example-robot-data); it is not installed"
        ) from exc
    for file in dist.files or ():
        posix = file.as_posix()
        if posix.endswith(f"example-robot-data/{_URDF}"):
            urdf = Path(dist.locate_file(file)).resolve()
            root = urdf.parents[len(Path(_URDF).parts) - 1]  # .../example-robot-data
            srdf = root / _SRDF
            if urdf.is_file() and srdf.is_file():
                return urdf, srdf, root.parent
    raise PandaNotFoundError(
        f"example-robot-data {dist.version} is installed but does not contain "
        f"{_URDF} and {_SRDF}"
    )


@functools.cache
def load_panda() -> PandaModel:
    """Load (once, then cached) the 7-DoF Panda with its fingers locked open.

    Returns:
        The shared :class:`PandaModel`. Its pinocchio objects must not be
        mutated; create per-user ``Data`` with :meth:`PandaModel.create_data`.

    Raises:
        PandaNotFoundError: ``example-robot-data`` is missing.
    """
    urdf, srdf, package_dir = find_panda_description()
    full = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(full, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(package_dir)])
    q_lock = pin.neutral(full)
    locked = []
    for name in ("panda_finger_joint1", "panda_finger_joint2"):
        jid = full.getJointId(name)
        q_lock[full.idx_qs[jid]] = FINGER_OPENING
        locked.append(jid)
    model, collision_model = pin.buildReducedModel(full, geom, locked, q_lock)
    names = tuple(model.names[i] for i in range(1, model.njoints))
    if names != ARM_JOINTS or model.nq != len(ARM_JOINTS):
        raise PandaNotFoundError(f"unexpected Panda joints {names} in {urdf}")
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    vel = np.array(model.velocityLimit, dtype=float)
    for a in (lower, upper, vel):
        a.setflags(write=False)
    return PandaModel(
        model=model,
        collision_model=collision_model,
        hand_frame_id=int(model.getFrameId(HAND_FRAME)),
        lower=lower,
        upper=upper,
        velocity_limit=vel,
        urdf_path=urdf,
        srdf_path=srdf,
        package_dir=package_dir,
    )

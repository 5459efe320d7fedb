"""The Franka Panda: reduced model, symbolic kinematics, collision distances and the MuJoCo scene.

The MuJoCo scene functions (:mod:`robot.panda.scene`) are imported on first
use, so that kinematics and collision checking do not load MuJoCo (nor fix
its ``MUJOCO_GL`` backend).
"""

from __future__ import annotations

import importlib
from typing import Any

from robot.panda.collision import CollisionCallback, CollisionWorld
from robot.panda.kinematics import IKResult, frame_pose, solve_cup_ik, symbolic_fk, tilt, tilt_versine
from robot.panda.model import ARM_JOINTS, FINGER_OPENING, HAND_FRAME, PandaModel, PandaNotFoundError, load_panda

__all__ = [
    "ARM_JOINTS",
    "FINGER_OPENING",
    "HAND_FRAME",
    "CollisionCallback",
    "CollisionWorld",
    "IKResult",
    "PandaModel",
    "PandaNotFoundError",
    "build_scene",
    "contacts",
    "frame_pose",
    "load_panda",
    "render_configurations",
    "set_configuration",
    "solve_cup_ik",
    "symbolic_fk",
    "tilt",
    "tilt_versine",
]

_SCENE = {"build_scene", "contacts", "render_configurations", "set_configuration"}


def __getattr__(name: str) -> Any:
    if name in _SCENE:
        return getattr(importlib.import_module("robot.panda.scene"), name)
    raise AttributeError(f"module 'robot.panda' has no attribute {name!r}")

"""The 2D point-reaching world: MuJoCo scene, simulated teacher and policy rollouts."""

from robot.point2d.rollout import Policy, rollout, success_rate
from robot.point2d.scene import POINT_RADIUS, PointScene, build_scene, scene_for
from robot.point2d.teacher import PathTracker, PointTeacher, VisibilityPlanner

__all__ = [
    "POINT_RADIUS",
    "PointScene",
    "build_scene",
    "scene_for",
    "VisibilityPlanner",
    "PathTracker",
    "PointTeacher",
    "Policy",
    "rollout",
    "success_rate",
]

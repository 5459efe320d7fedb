"""The 2D point-reaching world: MuJoCo scene, simulated teacher, held-out starts and policy rollouts."""

from robot.point2d.held_out import held_out_starts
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
    "held_out_starts",
    "Policy",
    "rollout",
    "success_rate",
]

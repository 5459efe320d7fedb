"""Task descriptions (TOML files) and their loader."""

from robot.tasks.loader import load_task
from robot.tasks.point2d import Point2DTask

__all__ = ["load_task", "Point2DTask"]

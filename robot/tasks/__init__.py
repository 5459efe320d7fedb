"""Task descriptions (TOML files), their loader and what the task kinds share.

Each kind's task and task-file parser live in its own package (``robot/<kind>/task.py``,
``robot/<kind>/task_file.py``); the loader reaches them through :data:`robot.registry.KINDS`.
"""

from robot.tasks.loader import load_task

__all__ = ["load_task"]

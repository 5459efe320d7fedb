"""Where a Panda task's held-out starts are kept: in memory, shipped with the package, or in a disk cache.

:func:`held_out_starts` reads them in that order and generates them (the world's generator) only when none
holds them; every file read is re-checked (its shape and each start's feasibility margin).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from robot.panda.task import PandaTask

__all__ = ["held_out_cache_path", "held_out_starts", "packaged_held_out_path", "task_key", "write_starts"]

#: Bump when the generator changes, so that stale disk caches are not reused.
HELD_OUT_VERSION = 3

_MEMORY: dict[str, np.ndarray] = {}


def task_key(task: PandaTask) -> str:
    """A digest of the task (without its policy space, which does not change which starts are held out)."""
    data = {k: v for k, v in task.to_dict().items() if k != "policy"}
    blob = json.dumps({"task": data, "version": HELD_OUT_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def packaged_held_out_path(task: PandaTask) -> Path:
    """The held-out starts shipped with the package for ``task`` (``robot/tasks/held_out/``, the cache's file
    name): the built-in tasks' starts as generated once, so that every machine judges by the same starts
    (they are IK solutions, whose last bits move with IPOPT's version, and a start kept or not by the
    teacher's check can flip with them)."""
    return Path(__file__).resolve().parents[1] / "tasks" / "held_out" / held_out_cache_path(task).name


def held_out_cache_path(task: PandaTask) -> Path:
    """Disk cache of the held-out starts: ``$XDG_CACHE_HOME`` (or ``~/.cache``)``/active-bgmm-policies/panda/``."""
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "active-bgmm-policies" / "panda" / f"held_out-{task.name}-{task_key(task)}.npy"


def held_out_starts(task: PandaTask, feasibility: Callable[[np.ndarray], float],
                    generate: Callable[[], np.ndarray]) -> np.ndarray:
    """The task's held-out starts (read-only): from memory, the package (:func:`packaged_held_out_path`), the
    disk cache (:func:`held_out_cache_path`), else ``generate()`` (then cached on disk and in memory)."""
    key = task_key(task)
    starts = _MEMORY.get(key)
    if starts is None:
        starts = next((s for s in (_read(p, task, feasibility) for p in (packaged_held_out_path(task),
                                                                          held_out_cache_path(task)))
                       if s is not None), None)
        if starts is None:
            starts = np.asarray(generate())
            _save(held_out_cache_path(task), starts)
        starts.setflags(write=False)
        _MEMORY[key] = starts
    return starts


def _read(path: Path, task: PandaTask, feasibility) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        starts = np.load(path)
    except (OSError, ValueError) as exc:
        warnings.warn(f"ignoring unreadable held-out cache {path}: {exc}", stacklevel=4)
        return None
    if starts.shape != (task.held_out_n, 7) or not all(feasibility(q) >= 0 for q in starts):
        warnings.warn(f"ignoring invalid held-out cache {path}", stacklevel=4)
        return None
    return starts


def write_starts(path: Path, starts: np.ndarray) -> None:
    """Write ``starts`` to ``path`` as ``.npy``, atomically (:func:`robot.session.atomic.write_bytes_atomic`),
    making its folder; ``OSError`` when it cannot."""
    from robot.session.atomic import write_bytes_atomic

    buf = io.BytesIO()
    np.save(buf, np.asarray(starts))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, buf.getvalue())


def _save(path: Path, starts: np.ndarray) -> None:
    try:
        write_starts(path, starts)
    except OSError as exc:
        warnings.warn(f"could not cache the held-out starts in {path}: {exc}", stacklevel=4)

"""Load a task by built-in name or from a TOML file, dispatching on its ``kind``."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from robot.errors import TaskError
from robot.registry import KINDS, resolve

__all__ = ["TASK_KINDS", "ALIASES", "builtin_task_names", "load_task", "task_from_dict"]

#: ``kind`` -> ``"module:function"`` of its task-file parser, ``parse_task(data, source)``
#: (from :data:`robot.registry.KINDS`). Imported lazily so that a kind's heavy
#: dependencies load only when used.
TASK_KINDS: dict[str, str] = {kind: entry.task for kind, entry in KINDS.items()}

#: Short names of built-in task files.
ALIASES: dict[str, str] = {"panda": "panda_box"}


def builtin_task_names() -> list[str]:
    """Names accepted by :func:`load_task` without a path (file stems and aliases)."""
    stems = {p.name[: -len(".toml")] for p in resources.files(__package__).iterdir()
             if p.name.endswith(".toml")}
    return sorted(stems | {a for a, target in ALIASES.items() if target in stems})


def _resolve(name_or_path: str | Path) -> tuple[Any, str]:
    """Return a readable file (package resource or path) and its display name."""
    if isinstance(name_or_path, str):
        stem = ALIASES.get(name_or_path, name_or_path)
        res = resources.files(__package__) / f"{stem}.toml"
        if "/" not in stem and "\\" not in stem and res.is_file():
            return res, f"{stem}.toml"
        if name_or_path in ALIASES:
            raise TaskError(
                f"task {name_or_path!r} is an alias of {stem!r}, but robot/tasks/{stem}.toml "
                f"is missing; built-in tasks: {', '.join(builtin_task_names())}"
            )
    path = Path(name_or_path)
    if path.is_dir():
        raise TaskError(f"task {str(path)!r} is a directory, not a TOML file")
    if not path.is_file():
        raise TaskError(
            f"task file {str(path)!r} not found; built-in tasks: {', '.join(builtin_task_names())}"
        )
    return path, str(path)


def load_task(name_or_path: str | Path) -> Any:
    """Load a task.

    Args:
        name_or_path: a built-in name (``"reach2d"``, ``"panda"`` = ``"panda_box"``),
            resolved to ``robot/tasks/<name>.toml``, or a path to a TOML file.

    Returns:
        The task object of :func:`task_from_dict`.

    Raises:
        TaskError: the file is missing or is not valid TOML, ``kind`` is missing
            or unknown, or the task's own validation fails.
    """
    file, source = _resolve(name_or_path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise TaskError(f"{source}: invalid TOML: {e}") from e
    except UnicodeDecodeError as e:
        raise TaskError(f"{source}: not UTF-8 text (byte {e.start}: {e.reason})") from e
    except OSError as e:
        raise TaskError(f"{source}: cannot be read ({e.strerror or e})") from e
    return task_from_dict(data, source)


def task_from_dict(data: dict, source: str = "<dict>") -> Any:
    """Build and check a task from a parsed table, dispatching on its ``kind``.

    ``TASK_KINDS[kind](data, source)`` parses it and checks what the
    data alone can tell; then the kind's ``validate`` hook
    (:class:`robot.registry.TaskKind`) makes the checks that need its geometry,
    teacher or collision world.

    Raises:
        TaskError: ``kind`` is missing or unknown, or a check fails (the message
            names ``source`` and the offending key).
    """
    kind = data.get("kind")
    if kind is None:
        raise TaskError(f"{source}: missing key 'kind' (one of: {', '.join(sorted(TASK_KINDS))})")
    if not isinstance(kind, str) or kind not in TASK_KINDS:
        raise TaskError(
            f"{source}: unknown kind {kind!r} (known kinds: {', '.join(sorted(TASK_KINDS))})"
        )
    try:
        parse = resolve(TASK_KINDS[kind])
    except (ImportError, AttributeError) as e:
        raise TaskError(
            f"{source}: task kind {kind!r} needs {TASK_KINDS[kind]}, which failed to import: {e}"
        ) from e
    task = parse(data, source)
    validate = KINDS[kind].validate if kind in KINDS else None
    if validate is not None:
        resolve(validate)(task)
    return task

"""Typed exceptions of the robot layer: task files, demonstrations (simulated and recorded) and sessions.

Their root is :class:`models.errors.ActiveBGMMError`, the root of every error of the
project; input problems also derive from :class:`ValueError`.
"""

from __future__ import annotations

from models.errors import ActiveBGMMError, InvalidInputError

__all__ = ["TaskError", "DemonstrationError", "DemonstrationFileError", "SessionError", "SessionBusyError"]


class TaskError(InvalidInputError):
    """A task description (TOML file or dict) is missing, malformed or inconsistent."""


class DemonstrationError(ActiveBGMMError, RuntimeError):
    """The simulated teacher could not produce an acceptable demonstration."""


class DemonstrationFileError(InvalidInputError):
    """A recorded demonstration file is unreadable or does not fit the task (the message names the file and row)."""


class SessionError(ActiveBGMMError, ValueError):
    """A session folder is missing, incomplete, from another version, or asked for something it cannot do."""


class SessionBusyError(SessionError):
    """Another process holds a session's lock (it is changing the session) and kept it past the timeout."""

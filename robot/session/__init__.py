"""Teaching sessions: recorded demonstrations in, the next queries out, in a folder that survives a crash.

The names below load their modules on first use (PEP 562), so that the command lines can read
:mod:`robot.session.settings` without importing numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from planner.lazy import lazy_exports

__all__ = [
    "AddResult",
    "DemonstrationReader",
    "NextQueries",
    "RecordedDemonstration",
    "Session",
    "SessionSettings",
    "SessionStatus",
    "read_demonstrations",
]

#: Where each exported name lives.
_HOMES = {
    "AddResult": ".results",
    "DemonstrationReader": ".demo_files",
    "NextQueries": ".results",
    "RecordedDemonstration": ".demo_files",
    "Session": ".session",
    "SessionSettings": ".settings",
    "SessionStatus": ".results",
    "read_demonstrations": ".demo_files",
}

if TYPE_CHECKING:
    from .demo_files import DemonstrationReader, RecordedDemonstration, read_demonstrations
    from .results import AddResult, NextQueries, SessionStatus
    from .session import Session
    from .settings import SessionSettings


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

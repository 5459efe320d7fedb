"""Teaching sessions: recorded demonstrations in, the next queries out, in a folder that survives a crash."""

from robot.session.demo_files import DemonstrationReader, RecordedDemonstration, read_demonstrations
from robot.session.session import AddResult, NextQueries, Session, SessionStatus
from robot.session.settings import SessionSettings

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

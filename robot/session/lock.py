"""The session lock: one writer at a time in a session folder, ``DIR/session.lock``.

Every operation that changes a session reads the manifest, changes it and writes it
back; two such operations at once would each write a manifest without the other's
change. :class:`SessionLock` makes them take turns: the second waits for the first
(up to a timeout, :data:`DEFAULT_TIMEOUT` = 10 s unless given) and then works on the
manifest the first committed, or fails with :class:`~robot.errors.SessionBusyError`
("session in use by pid ...").

Mechanism: an exclusive ``fcntl.flock`` on ``DIR/session.lock``, chosen over creating the
file with ``O_CREAT | O_EXCL`` (git's ``index.lock``) because the kernel releases a
``flock`` the moment its holder dies, whatever kills it (``SIGKILL``, a crash, the
machine's OOM killer). Whether a left-over lock file is stale is then the kernel's
verdict, not a guess from a process id that may have been reused, and two writers
that find the same stale file cannot both take it over: only one of them gets the
``flock``. With ``O_EXCL`` the stale file must be unlinked and created again, and a
second writer can unlink the first one's new lock in between.

The file holds its holder's pid, host and start time (one JSON line) for the
messages: a writer that finds the lock held names the holder, and one that takes
over a file whose holder ended without releasing it warns (:class:`StaleLockWarning`).
Releasing removes the file only while it is still the one this lock holds (another
writer may have replaced a file that was deleted by hand), then drops the ``flock``.
A writer that gets the ``flock`` on a file that its holder removed in the meantime
(between opening and locking) starts again on the new file. A process forked while
the lock is held (the planner's worker pool) closes its copy at once: the lock ends
with the process that took it.

``flock`` needs a local file system or one that forwards it (Linux NFS clients do,
as a POSIX lock); the lock is Unix-only, like the rest of the session's crash safety.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import socket
import time
import uuid
import warnings
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, Callable, TypeVar

from robot.errors import SessionBusyError, SessionError

__all__ = ["SessionLock", "StaleLockWarning", "LOCK_FILE", "DEFAULT_TIMEOUT", "exclusive"]

LOCK_FILE = "session.lock"
#: Seconds a writer waits for the lock by default: a few of the 2D tasks' refits. A ``next``
#: that plans for longer makes the others fail with :class:`~robot.errors.SessionBusyError`.
DEFAULT_TIMEOUT = 10.0
#: Seconds between two attempts while waiting.
POLL_INTERVAL = 0.05

#: The locks this process holds (kept alive: a lock dropped without ``release`` is held until the process ends).
_HELD: set[SessionLock] = set()


def _forget_in_child() -> None:
    """After a fork, in the child: close the held locks' descriptors (the lock stays the parent's)."""
    for lock in list(_HELD):
        lock._forget()
    _HELD.clear()


os.register_at_fork(after_in_child=_forget_in_child)


class StaleLockWarning(UserWarning):
    """A session lock file was left by a holder that ended without releasing it, and was taken over."""


class SessionLock:
    """An exclusive lock on a session folder, as a context manager (the module docstring).

    Example::

        with SessionLock("sess", timeout=5.0):
            ...  # read the manifest, change it, commit it

    Args:
        folder: the session folder (it must exist).
        timeout: seconds to wait for a held lock before failing (default
            :data:`DEFAULT_TIMEOUT`); ``0`` tries once.

    Raises:
        SessionError: ``timeout`` is negative or not finite.
    """

    def __init__(self, folder: Path | str, timeout: float = DEFAULT_TIMEOUT):
        try:
            timeout = float(timeout)
        except (TypeError, ValueError):
            raise SessionError(f"the session lock's timeout must be a number of seconds, got {timeout!r}") from None
        if not 0.0 <= timeout < float("inf"):
            raise SessionError(f"the session lock's timeout must be a finite number of seconds >= 0, got {timeout}")
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.timeout = timeout
        self._fd: int | None = None
        self._token = ""

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def __enter__(self) -> SessionLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()

    def acquire(self) -> SessionLock:
        """Take the lock, waiting up to ``timeout`` seconds while another writer holds it.

        Returns:
            ``self``.

        Raises:
            SessionBusyError: the lock is still held after ``timeout`` seconds.
            SessionError: the folder is missing, or the lock file cannot be created or locked.
        """
        if self._fd is not None:
            raise SessionError(f"{self.path}: this lock is held already")
        deadline = time.monotonic() + self.timeout
        while True:
            fd = self._open()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise SessionBusyError(self._busy_message()) from None
                time.sleep(min(POLL_INTERVAL, left))
                continue
            except OSError as exc:
                os.close(fd)
                raise SessionError(f"{self.path}: cannot lock ({exc.strerror or exc})") from exc
            if self._names(fd):
                break
            os.close(fd)  # its holder removed it between our open and flock: lock the new file
        try:
            self._take(fd)
        except BaseException:
            os.close(fd)
            raise
        return self

    def release(self) -> None:
        """Remove the lock file if it is still the one this lock holds, and drop the lock (idempotent)."""
        fd = self._fd
        if fd is None:
            return
        self._fd = None
        _HELD.discard(self)
        try:
            if self._names(fd) and self._holder(fd).get("token") == self._token:
                os.unlink(self.path)
        except OSError:  # the file is gone or unreadable: the flock below is what matters
            pass
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ internals

    def _open(self) -> int:
        try:
            return os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except FileNotFoundError:
            raise SessionError(f"{self.folder}: no such session folder") from None
        except OSError as exc:
            raise SessionError(f"{self.path}: cannot create the session lock ({exc.strerror or exc})") from exc

    def _names(self, fd: int) -> bool:
        """Whether ``self.path`` is still the file open as ``fd``."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return False
        own = os.fstat(fd)
        return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)

    def _take(self, fd: int) -> None:
        """With the flock held: warn about a previous holder's left-over record, then write ours."""
        previous = self._holder(fd)
        if previous:
            warnings.warn(f"{self.folder}: taking over a stale session lock: {_describe(previous)} "
                          f"{_why_stale(previous)}", StaleLockWarning, stacklevel=3)
        self._token = uuid.uuid4().hex
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": datetime.now(timezone.utc).isoformat(timespec="seconds"), "token": self._token}
        data = (json.dumps(record) + "\n").encode("utf-8")
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        os.fsync(fd)
        self._fd = fd
        _HELD.add(self)

    @staticmethod
    def _holder(fd: int) -> dict:
        """The holder's record in the open lock file (``{}`` when empty or unreadable)."""
        data = os.pread(fd, 4096, 0)
        try:
            record = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            return {"pid": None} if data.strip() else {}
        return record if isinstance(record, dict) else {"pid": None}

    def _busy_message(self) -> str:
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            holder: dict = {}
        else:
            try:
                holder = self._holder(fd)
            finally:
                os.close(fd)
        who = _describe(holder) if holder else "another process (pid not written yet)"
        return (f"{self.folder}: session in use by {who}; waited {self.timeout:g} s for it to finish. "
                f"Try again when that command has ended")

    def _forget(self) -> None:
        """In a forked child: close the inherited descriptor without touching the file."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _describe(holder: dict) -> str:
    """``pid 123 on host h (since 2025-01-01T12:00:00+00:00)`` from a lock record."""
    text = f"pid {holder.get('pid') or '?'}"
    if holder.get("host"):
        text += f" on {holder['host']}"
    if holder.get("started"):
        text += f" (since {holder['started']})"
    return text


def _why_stale(holder: dict) -> str:
    """Why a record whose file was not locked is stale, from the pid's liveness on this host."""
    pid = holder.get("pid")
    if holder.get("host") == socket.gethostname() and isinstance(pid, int) and pid > 0:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return "(that process has ended without releasing it)"
        except PermissionError:
            pass
        return "(that pid runs, but no longer holds the lock)"
    return "(its holder no longer holds the lock)"


_F = TypeVar("_F", bound=Callable[..., Any])


def exclusive(method: _F) -> _F:
    """Run a method of an object with a ``_locked()`` context (a :class:`~robot.session.Session`: its lock,
    and the manifest re-read from disk) inside it."""

    @functools.wraps(method)
    def locked(self: Any, *args: Any, **kwargs: Any) -> Any:
        with self._locked():
            return method(self, *args, **kwargs)

    return locked  # type: ignore[return-value]

"""Two writers at once lose nothing: the session lock, and the atomic writer under injected faults.

* Concurrent ``run_queries.py session add`` commands on one session all land in it.
* A held lock makes another writer fail after its timeout with a clear message (library and CLI).
* A lock left by a dead holder (a record naming an ended pid, a SIGKILLed holder, a holder that
  ended while a forked child lived on) is taken over with a warning.
* A write of :mod:`robot.session.atomic` killed or failing between its start and its commit
  leaves the committed file byte-identical and no half-written target (a writer that writes
  the target in place fails these tests).
"""

from __future__ import annotations

import builtins
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robot.errors import SessionBusyError, SessionError
from robot.point2d.world import Point2DWorld
from robot.session import Session, SessionSettings
from robot.session import atomic
from robot.session.demo_bytes import npz_bytes
from robot.session.lock import LOCK_FILE, SessionLock, StaleLockWarning
from robot.session.session import MANIFEST
from robot.tasks import load_task

ROOT = Path(__file__).resolve().parents[3]
ENV = os.environ | {"PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
FAST = dict(n_components=8, q_components=3)
N_WRITERS = 4
KILLED = 17  # exit code of a child killed by an injected fault


@pytest.fixture(scope="module")
def demos():
    """The reach2d teacher's two initial demonstrations."""
    world = Point2DWorld(load_task("reach2d"), seed=0)
    return [world.demonstrate(s) for s in world.initial_starts()]


@pytest.fixture()
def session(tmp_path, demos) -> Path:
    """A reach2d session folder holding the two initial demonstrations (small models)."""
    folder = tmp_path / "s"
    Session.create(folder, "reach2d", demonstrations=demos, settings=SessionSettings(**FAST))
    return folder


def _extra_files(folder: Path, demo, n: int) -> list[Path]:
    """``n`` distinct valid demonstration files: ``demo`` shifted slightly in x1."""
    files = []
    for i in range(n):
        shift = np.array([0.0, 0.002 * (i + 1)])
        p = folder / f"extra{i}.npz"
        p.write_bytes(npz_bytes(demo.states + shift, demo.actions))
        files.append(p)
    return files


def _fork(child) -> int:
    """Run ``child()`` in a forked process and return its pid (the child always ends with ``os._exit``)."""
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            child()
        except BaseException:
            code = 3
        finally:
            os._exit(code)
    return pid


def _exit_code(pid: int) -> int:
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


# ----------------------------------------------------------------------------- concurrent writers

CLI_SERVER = r"""
import json, os, sys, tempfile
import run_queries, robot.session, planner.loop, robot.point2d.world, robot.tasks  # imported once, before any fork
print("ready", flush=True)
for line in sys.stdin:  # a JSON list of command lines: run them all at once, each in its own process
    runs = []
    for argv in json.loads(line):
        out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
        pid = os.fork()
        if pid == 0:
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            code = 1
            try:
                code = run_queries.main(argv)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        runs.append((pid, out, err))
    results = []
    for pid, out, err in runs:
        code = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
        out.seek(0)
        err.seek(0)
        results.append([code, out.read().decode(), err.read().decode()])
    print(json.dumps(results), flush=True)
"""


class _CommandLines:
    """One process with the command line imported that runs ``run_queries.py`` command lines in forked children."""

    def __init__(self):
        self._proc = subprocess.Popen([sys.executable, "-c", CLI_SERVER], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True, env=ENV)
        assert self._proc.stdout.readline().strip() == "ready"

    def start(self, *argvs: list) -> None:
        """Start the command lines ``argvs`` together (each in its own process)."""
        self._proc.stdin.write(json.dumps([[str(a) for a in argv] for argv in argvs]) + "\n")
        self._proc.stdin.flush()

    def results(self) -> list[tuple[int, str, str]]:
        """``(exit code, stdout, stderr)`` of each command line started last, once all have ended."""
        return [tuple(r) for r in json.loads(self._proc.stdout.readline())]

    def close(self) -> None:
        self._proc.stdin.close()
        self._proc.wait(timeout=60)


@pytest.fixture(scope="module")
def command_lines():
    runner = _CommandLines()
    yield runner
    runner.close()


def test_concurrent_session_adds_all_land_in_the_session(tmp_path, session, demos, command_lines):
    """N ``session add`` processes load the same manifest, then commit in turn: every success is in the session."""
    files = _extra_files(tmp_path, demos[0], N_WRITERS)
    with SessionLock(session):  # all of them load the session (two demonstrations), then wait here
        command_lines.start(*[["session", "add", session, f, "--wait", "60"] for f in files])
        time.sleep(1.0)
    results = command_lines.results()
    added = {}
    for f, (code, out, err) in zip(files, results):
        assert "Traceback" not in err, err
        if code == 0:
            m = re.search(r"added (demos/\d+\.npz) \(\d+ samples from (.+)\); (\d+) demonstrations", out)
            assert m and m.group(2) == str(f), out
            added[str(f)] = (m.group(1), int(m.group(3)))
        else:
            assert code == 2 and "session in use" in err, (out, err)
    assert len(added) == N_WRITERS  # 60 s of waiting is enough for three refits
    s = Session.load(session)  # every listed file matches its hash
    entries = s.manifest["demonstrations"]
    assert len(entries) == 2 + len(added) == len(s.demonstrations())
    by_source = {e["source"]: e["file"] for e in entries}
    for source, (file, _) in added.items():
        assert by_source[source] == file
    assert sorted(n for _, n in added.values()) == list(range(3, 3 + len(added)))
    assert len({e["digest"] for e in entries}) == len(entries)
    assert not (session / LOCK_FILE).exists()


# ----------------------------------------------------------------------------- a held lock

def test_a_held_lock_fails_the_second_writer_after_its_timeout(session, demos):
    before = (session / MANIFEST).read_bytes()
    s = Session.load(session)
    s.lock_timeout = 0.3
    d = demos[0]
    with SessionLock(session) as held:
        assert held.held and json.loads((session / LOCK_FILE).read_text())["pid"] == os.getpid()
        t0 = time.monotonic()
        with pytest.raises(SessionBusyError, match=rf"session in use by pid {os.getpid()} on "):
            SessionLock(session, timeout=0.3).acquire()
        assert time.monotonic() - t0 >= 0.3
        with pytest.raises(SessionBusyError, match=rf"session in use by pid {os.getpid()}.*waited 0\.3 s"):
            s.add_demonstration(d.states + np.array([0.0, 0.002]), d.actions)
    assert issubclass(SessionBusyError, SessionError)
    assert (session / MANIFEST).read_bytes() == before
    assert not (session / LOCK_FILE).exists()  # released: removed
    with SessionLock(session, timeout=0):  # free again: no wait
        pass


def test_the_cli_prints_a_busy_session_as_a_clean_error(tmp_path, session, demos, command_lines):
    (extra,) = _extra_files(tmp_path, demos[0], 1)
    with SessionLock(session):
        command_lines.start(["session", "add", session, extra, "--wait", "0.2"])
        ((code, out, err),) = command_lines.results()
    assert code == 2 and "Traceback" not in err, err
    assert f"run-queries session add: error: {session}: session in use by pid {os.getpid()}" in err


def test_release_removes_only_its_own_lock_file(session):
    first = SessionLock(session).acquire()
    (session / LOCK_FILE).unlink()  # removed by hand: the next writer makes a new file
    second = SessionLock(session, timeout=0).acquire()
    first.release()
    assert json.loads((session / LOCK_FILE).read_text())["pid"] == os.getpid() and second.held
    with pytest.raises(SessionBusyError):
        SessionLock(session, timeout=0).acquire()
    second.release()
    assert not (session / LOCK_FILE).exists()


def test_bad_lock_arguments_are_typed_errors(tmp_path):
    with pytest.raises(SessionError, match="timeout must be a finite number of seconds >= 0, got -1.0"):
        SessionLock(tmp_path, timeout=-1)
    with pytest.raises(SessionError, match="no such session folder"):
        SessionLock(tmp_path / "missing").acquire()


# ----------------------------------------------------------------------------- stale locks

def test_a_lock_record_of_an_ended_process_is_taken_over_with_a_warning(session):
    dead = _fork(lambda: None)
    assert _exit_code(dead) == 0
    (session / LOCK_FILE).write_text(json.dumps({"pid": dead, "host": socket.gethostname(),
                                                 "started": "2020-01-01T00:00:00+00:00"}) + "\n")
    with pytest.warns(StaleLockWarning, match=rf"stale session lock: pid {dead} on .*that process has ended"):
        lock = SessionLock(session, timeout=0).acquire()
    assert json.loads((session / LOCK_FILE).read_text())["pid"] == os.getpid()
    lock.release()
    assert not (session / LOCK_FILE).exists()


def test_the_lock_of_a_sigkilled_holder_is_taken_over(session):
    read_fd, write_fd = os.pipe()

    def hold():
        SessionLock(session).acquire()
        os.write(write_fd, b"held\n")
        time.sleep(60)

    pid = _fork(hold)
    try:
        assert os.read(read_fd, 5) == b"held\n"
        with pytest.raises(SessionBusyError, match=f"pid {pid}"):
            SessionLock(session, timeout=0.1).acquire()
    finally:
        os.kill(pid, signal.SIGKILL)
        _exit_code(pid)
        os.close(read_fd)
        os.close(write_fd)
    with pytest.warns(StaleLockWarning, match=rf"pid {pid} .*that process has ended"):
        with SessionLock(session, timeout=0):
            pass


def test_a_forked_child_does_not_keep_the_lock_of_its_ended_parent(session):
    """A holder forks (the planner's pool) and ends without releasing: its child, still running, does not hold it."""
    read_fd, write_fd = os.pipe()

    def parent():
        SessionLock(session).acquire()
        child = os.fork()
        if child == 0:  # runs on with the parent's descriptors
            time.sleep(60)
            os._exit(0)
        os.write(write_fd, f"{child}\n".encode())
        os._exit(0)  # ends holding the lock

    pid = _fork(parent)
    child = int(os.read(read_fd, 32).decode())
    try:
        assert _exit_code(pid) == 0
        os.kill(child, 0)  # the child still runs
        with pytest.warns(StaleLockWarning, match=f"pid {pid}"):
            with SessionLock(session, timeout=0):
                pass
    finally:
        os.kill(child, signal.SIGKILL)
        os.close(read_fd)
        os.close(write_fd)


# ----------------------------------------------------------------------------- faults inside the writer

class _DiesMidWrite:
    """A file whose first ``write`` writes half of its data, then ends the process."""

    def __init__(self, fh):
        self._fh = fh

    def write(self, data):
        self._fh.write(data[: len(data) // 2])
        self._fh.flush()
        os._exit(KILLED)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._fh.__exit__(*exc)

    def __getattr__(self, name):
        return getattr(self._fh, name)


def _die_mid_write() -> None:
    """Files opened for writing (``open``, ``io.open``, ``os.fdopen``, ``Path.open``), ``os.write``: die halfway."""
    real_open, real_write = io.open, os.write

    def dying_open(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        return _DiesMidWrite(fh) if set(mode) & set("wax+") else fh

    def dying_write(fd, data):
        real_write(fd, bytes(data)[: len(data) // 2])
        os._exit(KILLED)

    io.open = builtins.open = dying_open
    os.write = dying_write


def _die_at(name: str):
    def inject() -> None:
        setattr(os, name, lambda *args, **kwargs: os._exit(KILLED))
    return inject


FAULTS = {"mid-write": _die_mid_write, "at-fsync": _die_at("fsync"), "at-replace": _die_at("replace")}


def _visible(folder: Path) -> dict[str, bytes]:
    """Every file of a session folder but the writer's temporaries (``.*.tmp``, which readers ignore)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and not (p.name.startswith(".") and p.name.endswith(".tmp"))}


@pytest.mark.parametrize("target", ["manifest", "new file"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_write_killed_midway_leaves_the_committed_file(session, fault, target):
    """The process dies between the start of a write and its commit: the old file stays whole, no new one appears."""
    path = session / (MANIFEST if target == "manifest" else "demos/009.npz")
    before = _visible(session)
    manifest = Session.load(session).manifest
    data = (json.dumps(manifest | {"monitor": {"n_demos": 99}}, indent=1) + "\n").encode() * 50

    def write():
        FAULTS[fault]()
        atomic.write_bytes_atomic(path, data)

    assert _exit_code(_fork(write)) == KILLED  # the fault was reached before the write returned
    assert _visible(session) == before  # byte-identical; nothing half-written under a real name
    assert Session.load(session).manifest == manifest
    atomic.remove_temporaries(session)
    atomic.write_bytes_atomic(path, data)  # and the next write succeeds
    assert path.read_bytes() == data


@pytest.mark.parametrize("call", ["fsync", "replace"])
def test_a_failing_write_raises_and_leaves_the_committed_file(session, monkeypatch, call):
    path = session / MANIFEST
    before = _visible(session)

    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, call, fail)
    with pytest.raises(OSError, match="No space left"):
        atomic.write_json_atomic(path, {"half": "written"})
    monkeypatch.undo()
    assert _visible(session) == before
    assert not list(session.glob(".*.tmp"))  # the temporary is removed on failure

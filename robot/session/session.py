"""A teaching session: a folder holding everything the next round of queries needs.

Layout (``DIR/``)::

    manifest.json      the commit point: format, task file and its SHA-256, settings, the
                       demonstrations (file, SHA-256 of the file, hash of the numbers, samples,
                       source), the rounds (queries, monitor, the learner's state after the
                       round: strategy random state, last q = the warm start), the last monitor
    task.toml          the task file, copied
    demos/000.npz ...  the demonstrations (states, actions), in the order they were added
    rounds/000.json    each round's queries and the planner's result; rounds/000.png its picture
    policy.json        the exported policy parameters (``export``)
    session.lock       held by the process changing the session (:mod:`robot.session.lock`)

Every file is written atomically (:mod:`robot.session.atomic`) and ``manifest.json`` is
written last: a process killed at any moment leaves the previous manifest or the new
one, and the manifest lists only files that were completely written before it. A file
the manifest does not list (left by a killed ``add``) is not part of the session and is
overwritten by the next ``add``.

Every operation that changes the session holds the session lock from reading the
manifest to committing it, and reads the manifest from disk once it has the lock:
two processes working on one session take turns, and the second builds on what the
first committed (a :class:`Session` object's manifest may be older than the disk's).

The queries of a session are those of the simulated loop
(:class:`planner.loop.ActiveLearner`) with the same demonstrations, settings and seed:
round ``r`` is planned by a learner fitted on the session's demonstrations and
restored to the state recorded after round ``r - 1``.
"""

from __future__ import annotations

import io
import json
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from models.errors import ActiveBGMMError

from robot.errors import SessionError, TaskError
from robot.demonstration import Demonstration
from robot.session.atomic import remove_temporaries, sha256_bytes, write_bytes_atomic, write_json_atomic
from robot.session.demo_bytes import npz_bytes
from robot.session.demo_files import DemonstrationReader, RecordedDemonstration, read_demonstrations
from robot.session.lock import DEFAULT_TIMEOUT, SessionLock, exclusive
from robot.session.results import AddResult, NextQueries, SessionStatus
from robot.session.settings import SessionSettings
from robot.session.simulated import SimulatedRuns

__all__ = ["Session", "NextQueries", "AddResult", "SessionStatus", "FORMAT", "VERSION", "MANIFEST"]

FORMAT = "active-bgmm-session"
VERSION = 1
MANIFEST = "manifest.json"
TASK_FILE = "task.toml"

def _task_bytes(task: str | Path) -> bytes:
    """The bytes of a task file given by built-in name or path (the loader's resolution)."""
    from robot.tasks.loader import _resolve

    file, _ = _resolve(task)
    return file.read_bytes()


class Session(SimulatedRuns):
    """A teaching session folder (see the module docstring); make one with :meth:`create`, open with :meth:`load`.

    Example::

        s = Session.create("sess", "reach2d", demos=["demo0.csv", "demo1.npz"])
        nxt = s.next_queries(k=3)            # NextQueries: ranked states to demonstrate from
        s.add_demonstration(states, actions) # validated, written, manifest updated, refitted
        s.status()                           # SessionStatus

    Attributes:
        lock_timeout: seconds an operation that changes the session waits for another
            process's to end (:class:`~robot.session.lock.SessionLock`) before failing with
            :class:`~robot.errors.SessionBusyError`.
    """

    lock_timeout: float = DEFAULT_TIMEOUT
    _lock: SessionLock | None = None

    def __init__(self, folder: Path, manifest: dict, task: Any):
        self.folder = Path(folder)
        self._manifest = manifest
        self.task = task
        self.settings = SessionSettings.from_dict(manifest["settings"])

    # ------------------------------------------------------------------ create / load

    @classmethod
    def create(cls, folder: Path | str, task: str | Path, demos: Iterable[Path | str] = (),
               *, demonstrations: Iterable[Demonstration] = (), settings: SessionSettings | None = None,
               strategy_default: bool = True, lock_timeout: float = DEFAULT_TIMEOUT) -> Session:
        """Create a session in ``folder`` (new, or an empty folder).

        Args:
            task: a built-in task name or a TOML path (copied into the session).
            demos: demonstration files or folders (:func:`~robot.session.demo_files.read_demonstrations`).
            demonstrations: demonstrations given as objects (e.g. a simulated teacher's).
            settings: the model settings (default :class:`SessionSettings`); the strategy is
                fixed to the task kind's default when ``None``.
            lock_timeout: seconds to wait for another process creating a session in ``folder``.

        Raises:
            SessionError: ``folder`` is a file or holds files already.
            SessionBusyError: another process held the folder's lock for ``lock_timeout`` seconds.
            TaskError, DemonstrationFileError: the task or a demonstration does not load.
        """
        from robot.tasks import load_task

        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise SessionError(f"{folder}: is a file, not a folder")
        if folder.is_dir() and any(folder.iterdir()):
            raise SessionError(f"{folder}: already holds files; a session needs a new or empty folder")
        data = _task_bytes(task)
        loaded = load_task(task)
        settings = settings or SessionSettings()
        if settings.strategy is None and strategy_default:
            from planner.loop import default_strategy
            from robot.registry import resolve, task_kind

            settings = SessionSettings.from_dict(
                settings.to_dict() | {"strategy": default_strategy(resolve(task_kind(loaded.kind).world))})
        records = read_demonstrations(list(demos), loaded, settings.tolerance) if demos else []
        reader = DemonstrationReader(loaded, settings.tolerance)
        seen = {r.digest: r.source for r in records}
        for i, d in enumerate(demonstrations):
            rec = reader.from_arrays(d.states, d.actions, source=str(d.info.get("source", f"<demonstration {i}>")))
            if rec.digest in seen:
                raise SessionError(f"{rec.source}: the same demonstration as {seen[rec.digest]}")
            seen[rec.digest] = rec.source
            records.append(rec)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "demos").mkdir(exist_ok=True)
            (folder / "rounds").mkdir(exist_ok=True)
        except OSError as exc:
            raise SessionError(f"{folder}: cannot create the session folder ({exc.strerror})") from exc
        with SessionLock(folder, timeout=lock_timeout):
            if (folder / MANIFEST).exists():  # another process created it since the check above
                raise SessionError(f"{folder}: already holds files; a session needs a new or empty folder")
            write_bytes_atomic(folder / TASK_FILE, data)
            manifest = {
                "format": FORMAT,
                "version": VERSION,
                "task": {"file": TASK_FILE, "sha256": sha256_bytes(data), "name": loaded.name, "kind": loaded.kind},
                "settings": settings.to_dict(),
                "demonstrations": [],
                "rounds": [],
                "monitor": None,
            }
            session = cls(folder, manifest, _load_task_file(folder))
            session.lock_timeout = lock_timeout
            session._write_demos(records, manifest["demonstrations"])
            session._commit(manifest)
        return session

    @classmethod
    def load(cls, folder: Path | str) -> Session:
        """Open a session; checks the format, the task file and every demonstration file against its hash.

        Raises:
            SessionError: no session there, another format or version, a file missing or changed.
        """
        folder = Path(folder)
        path = folder / MANIFEST
        if not folder.is_dir():
            raise SessionError(f"{folder}: no such session folder")
        if not path.is_file():
            raise SessionError(f"{folder}: not a session (no {MANIFEST})")
        try:
            manifest = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SessionError(f"{path}: not a valid manifest ({exc})") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise SessionError(f"{path}: not an {FORMAT} manifest")
        if manifest.get("version") != VERSION:
            raise SessionError(f"{path}: session version {manifest.get('version')!r}, this tool reads {VERSION}")
        cls._check_file(folder, manifest["task"]["file"], manifest["task"]["sha256"])
        for entry in manifest["demonstrations"]:
            cls._check_file(folder, entry["file"], entry["sha256"])
        return cls(folder, manifest, _load_task_file(folder))

    @staticmethod
    def _check_file(folder: Path, name: str, sha: str) -> None:
        p = folder / name
        if not p.is_file():
            raise SessionError(f"{p}: listed in {MANIFEST} but missing")
        if sha256_bytes(p.read_bytes()) != sha:
            raise SessionError(f"{p}: changed since it was added (SHA-256 differs from {MANIFEST})")

    # ------------------------------------------------------------------ state on disk

    @property
    def manifest(self) -> dict:
        """A copy of the committed manifest."""
        return json.loads(json.dumps(self._manifest))

    @property
    def n_demos(self) -> int:
        return len(self._manifest["demonstrations"])

    @property
    def rounds(self) -> list[dict]:
        return self.manifest["rounds"]

    @contextmanager
    def _locked(self) -> Iterator[None]:
        """Hold the session lock and re-read the committed manifest (re-entrant: a nested call only holds on)."""
        if self._lock is not None and self._lock.held:
            yield
            return
        with SessionLock(self.folder, timeout=self.lock_timeout) as lock:
            self._lock = lock
            try:
                self._manifest = type(self).load(self.folder)._manifest
                yield
            finally:
                self._lock = None

    def _commit(self, manifest: dict) -> None:
        write_json_atomic(self.folder / MANIFEST, manifest)
        self._manifest = manifest

    def _write_demos(self, records: list[RecordedDemonstration], entries: list[dict]) -> None:
        """Write each demonstration's file (not yet committed) and append its manifest entry to ``entries``."""
        for rec in records:
            name = f"demos/{len(entries):03d}.npz"
            data = npz_bytes(rec.demonstration.states, rec.demonstration.actions)
            write_bytes_atomic(self.folder / name, data)
            entries.append({"file": name, "sha256": sha256_bytes(data), "digest": rec.digest,
                            "samples": int(len(rec.demonstration.states)), "source": rec.source})

    def demonstrations(self) -> list[Demonstration]:
        """The session's demonstrations, read from their files (in the order they were added)."""
        out = []
        for entry in self._manifest["demonstrations"]:
            with np.load(io.BytesIO((self.folder / entry["file"]).read_bytes()), allow_pickle=False) as z:
                states, actions = z["states"], z["actions"]
            out.append(Demonstration(states=states, actions=actions, start=states[0], dt=float(self.task.dt),
                                     reached=False, info={"source": entry["source"], "file": entry["file"]}))
        return out

    def learner(self, jobs: int | None = None, state: dict | None = None, extra: list = ()):
        """An :class:`~planner.loop.ActiveLearner` fitted on the session's demonstrations and ``extra`` ones
        (no round restored), its fit continuing the warm-started fits of ``state`` (``None``: the last round's;
        ``{}``: none, a first fit)."""
        demos, rounds = self.demonstrations() + list(extra), self._manifest["rounds"]
        if not demos:
            raise SessionError(f"{self.folder}: the session holds no demonstrations yet; add one first")
        state = (rounds[-1]["state"] if rounds else None) if state is None else state
        return self.settings.learner(self.task, demonstrations=demos, jobs=jobs, state=state)

    # ------------------------------------------------------------------ operations

    @exclusive
    def add_demonstration(self, states, actions, source: str = "<code>") -> AddResult:
        """Validate a demonstration against the task, write it, commit it and refit the policy.

        Raises:
            DemonstrationFileError: a check of :class:`~robot.session.demo_files.DemonstrationReader`
                fails, or the session already holds the same demonstration.
        """
        rec = DemonstrationReader(self.task, self.settings.tolerance).from_arrays(states, actions, source=source)
        return self._add([rec])

    @exclusive
    def add_files(self, paths: Iterable[Path | str]) -> AddResult:
        """Validate and add demonstration files (or folders of them), in order; committed together."""
        known = {e["digest"]: f"{e['file']} (from {e['source']})" for e in self._manifest["demonstrations"]}
        records = read_demonstrations(list(paths), self.task, self.settings.tolerance, known=known)
        return self._add(records)

    @exclusive
    def _add(self, records: list[RecordedDemonstration]) -> AddResult:
        from robot.errors import DemonstrationFileError

        for e in self._manifest["demonstrations"]:
            for rec in records:
                if rec.digest == e["digest"]:
                    raise DemonstrationFileError(
                        f"{rec.source}: the same demonstration as {e['file']} (from {e['source']}) already in the session")
        remove_temporaries(self.folder / "demos")
        manifest = self.manifest
        self._write_demos(records, manifest["demonstrations"])
        # refit on everything (cheap: the query planner is not built) for the monitor
        learner = self.learner(extra=[r.demonstration for r in records])
        monitor = learner.predicted_success()
        manifest["monitor"] = {"n_demos": len(manifest["demonstrations"]), "predicted_success": monitor,
                               "would_stop": learner.would_stop(monitor),
                               "reproduction_error": learner.reproduction_error()}
        self._commit(manifest)
        last = manifest["demonstrations"][-1]
        return AddResult(file=last["file"], source=last["source"], samples=last["samples"],
                         n_demos=len(manifest["demonstrations"]),
                         n_components=int(learner.policy.predictive_.n_components), predicted_success=monitor,
                         would_stop=manifest["monitor"]["would_stop"],
                         reproduction_error=manifest["monitor"]["reproduction_error"])

    @exclusive
    def next_queries(self, k: int = 1, *, figure: bool = True, jobs: int | None = None) -> NextQueries:
        """Plan the next ``k`` queries (the strategy's ranked states), write the round and its picture.

        Asking again before a new demonstration re-plans that round from the same state (same
        ``k``: the same queries), replacing it.
        """
        from robot.session.settings import check_int

        k = check_int("k", k, 1, 100)
        rounds = self._manifest["rounds"]
        n = self.n_demos
        replace = bool(rounds) and rounds[-1]["n_demos"] == n
        index = len(rounds) - 1 if replace else len(rounds)
        base = rounds[index - 1]["state"] if index > 0 else None
        learner = self.learner(jobs=jobs, state=base or {})
        if base is not None:
            learner.restore(base)
        monitor = learner.observe_monitor()
        res, sres = learner.propose(k)
        stop = learner.would_stop(monitor)
        error = learner.reproduction_error()
        name = f"rounds/{index:03d}"
        fig = None
        if figure:
            from robot.registry import query_figure

            try:
                p = query_figure(self.task.kind, learner, np.asarray(sres.queries)[:k], self.folder / f"{name}.png")
                fig = None if p is None else f"{name}.png"
            except (ActiveBGMMError, OSError, RuntimeError) as exc:  # a picture must not lose a round
                fig = None
                warnings.warn(f"no picture for round {index}: {exc}", stacklevel=2)
        queries = learner.world.units.to_task(np.asarray(sres.queries)[:k])  # the task file's units
        result = NextQueries(
            round=index, n_demos=n, strategy=learner.strategy.name,
            queries=tuple(tuple(float(v) for v in q) for q in queries),
            scores=tuple(float(v) for v in np.asarray(sres.scores)[:k]), predicted_success=monitor, would_stop=stop,
            q_entropy=None if res is None else float(res.q_entropy), file=f"{name}.json", figure=fig,
            reproduction_error=error)
        write_json_atomic(self.folder / result.file,
                          result.to_dict() | {"strategy_info": dict(sres.info),
                                              "result": None if res is None else res.to_dict()})
        manifest = self.manifest
        entry = {"index": index, "n_demos": n, "demonstrated": False, "queries": [list(q) for q in result.queries],
                 "predicted_success": monitor, "would_stop": stop, "file": result.file, "state": learner.state(),
                 "record": None}
        manifest["rounds"] = manifest["rounds"][:index] + [entry]
        manifest["monitor"] = {"n_demos": n, "predicted_success": monitor, "would_stop": stop,
                               "reproduction_error": error}
        self._commit(manifest)
        return result

    def status(self) -> SessionStatus:
        """Rounds, demonstrations, the last monitor and the stopping rule's verdict (read from the manifest)."""
        m = self._manifest
        mon = m.get("monitor") or {}
        last = m["rounds"][-1]["queries"] if m["rounds"] else []
        return SessionStatus(
            folder=str(self.folder), task=m["task"]["name"], kind=m["task"]["kind"], strategy=self.settings.strategy,
            seed=self.settings.seed, rounds=len(m["rounds"]), demonstrations=len(m["demonstrations"]),
            predicted_success=mon.get("predicted_success"), would_stop=bool(mon.get("would_stop", False)),
            stop_at=self.settings.stop_at, monitor_demos=mon.get("n_demos"),
            last_queries=tuple(tuple(q) for q in last), reproduction_error=mon.get("reproduction_error"),
            max_reproduction_error=self.settings.max_reproduction_error)

    @exclusive
    def export_policy(self, path: Path | str | None = None) -> Path:
        """Write the executed policy in full as JSON (default ``DIR/policy.json``) and return the path.

        The file (:mod:`models.policy_file`) holds the BGMM's Student-t predictive, the tracker
        (gain, goal, covariance model), the stabilizer chosen, the task's length unit and the
        session's settings; :func:`models.policy_file.load_policy` reads it back into an object whose
        actions are the session's executed policy's, in the task file's units.
        """
        from models.policy_file import policy_to_dict

        learner = self.learner()
        data = policy_to_dict(learner.poe, length_unit=learner.world.units.length, stabilizer=learner.stabilizer_used)
        data |= {"task": self._manifest["task"]["name"], "kind": self._manifest["task"]["kind"],
                 "n_demos": self.n_demos, "settings": self.settings.to_dict()}
        path = self.folder / "policy.json" if path is None else Path(path)
        write_json_atomic(path, data)
        return path


def _load_task_file(folder: Path) -> Any:
    from robot.tasks import load_task

    try:
        return load_task(folder / TASK_FILE)
    except TaskError as exc:
        raise SessionError(f"{folder / TASK_FILE}: the session's task no longer loads: {exc}") from exc

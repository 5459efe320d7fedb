"""Recorded demonstrations from files: NPZ and CSV, validated against the task.

One file holds one demonstration of ``T`` samples:

* **NPZ** with ``states`` ``(T, Dx)`` and either ``actions`` ``(T, Du)``, or the
  sample times ``t`` ``(T,)``, or a scalar period ``dt``;
* **CSV** with a header row, columns ``x0 .. x{Dx-1}`` and ``u0 .. u{Du-1}``,
  or ``t`` and ``x0 .. x{Dx-1}``.

Without actions they are the forward finite differences of the states,

.. math::
    u_i = \\frac{x_{i+1} - x_i}{t_{i+1} - t_i} \\quad (i < T - 1), \\qquad u_{T-1} = u_{T-2},

the discrete dynamics ``x_{t+1} = x_t + dt u_t`` the simulated teacher records.

Every check raises a :class:`~robot.errors.DemonstrationFileError` whose message
starts with the file and names the row (``row i`` counts samples from 0; a CSV
message also gives its line): non-finite values, a state or action dimension that
does not match the task, fewer than 2 samples, times that do not increase, a path
whose extent is orders of magnitude off the region's (a unit mistake,
:attr:`DemonstrationReader.EXTENT_RATIO`), states outside the task's region or inside
an obstacle by more than ``tolerance`` (a fraction of the task's length unit), actions
above the task's actuator limit (:attr:`DemonstrationReader.ACTION_SLACK`), and the
same demonstration twice.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from robot.errors import DemonstrationFileError
from planner.defaults import TOLERANCE
from robot.demonstration import Demonstration
from robot.session.demo_bytes import demonstration_hash

__all__ = [
    "DEMO_SUFFIXES",
    "MAX_SAMPLES",
    "RecordedDemonstration",
    "DemonstrationReader",
    "read_demonstrations",
    "demonstration_files",
]

#: File suffixes read from a folder of demonstrations.
DEMO_SUFFIXES = (".npz", ".csv")
#: Largest number of samples of one demonstration (a bound on memory and fit time).
MAX_SAMPLES = 200_000


@dataclass(frozen=True)
class RecordedDemonstration:
    """A validated demonstration read from a file.

    Attributes:
        demonstration: the :class:`~robot.demonstration.Demonstration` (``info["source"]``: the file).
        source: the file it was read from.
        digest: :func:`demonstration_hash` of its numbers.
        derived_actions: whether the actions are finite differences of the states.
    """

    demonstration: Demonstration
    source: str
    digest: str
    derived_actions: bool


class DemonstrationReader:
    """Reads demonstration files and checks them against ``task``.

    Args:
        task: the task (``state_dim``, ``action_dim``, ``low``, ``high``, ``dt``, ``length_unit``,
            ``action_limit`` with ``action_limit_name`` and ``action_limit_hint``, and, where it has obstacles, ``clearance(X)``, or its kind's world's
            ``state_clearance(task, X)``).
        tolerance: how far a state may lie outside the region or inside an obstacle, in units of
            the task's length unit ``task.length_unit`` (a 2D task's: half the region's largest side;
            recorded data are noisy). The distance allowed is ``tolerance * task.length_unit``.

    Attributes:
        tolerance: the ``tolerance`` given (a fraction of the length unit).
        allowance: the distance it allows, ``tolerance * task.length_unit``, in the task's units.
    """

    #: A path's extent (the diagonal of its states' bounding box) must lie within
    #: ``[D / EXTENT_RATIO, D * EXTENT_RATIO]``, ``D`` the region's diagonal (both in the task's own
    #: units): outside, the file is most likely in another unit (metres for a millimetre task give
    #: a path 1000x too small; the region check alone misses it, the path lying near the origin).
    #: A path that does not move (extent 0) is left to the other checks.
    EXTENT_RATIO = 1e2
    #: The kinds whose states are positions in a length unit, where :attr:`EXTENT_RATIO` applies (the
    #: Panda's are joint angles, bounded by the joint limits that the region check applies).
    EXTENT_KINDS = ("point2d",)
    #: An action passes when every ``|u_i| <= (1 + ACTION_SLACK) * task.action_limit[i]`` (exactly the
    #: limit passes; the slack only absorbs the rounding of a file's numbers or of a finite difference).
    ACTION_SLACK = 1e-6

    def __init__(self, task: Any, tolerance: float = TOLERANCE):
        if not (math.isfinite(tolerance) and tolerance >= 0):
            raise DemonstrationFileError(f"tolerance must be finite and >= 0, got {tolerance!r}")
        self.task = task
        self.tolerance = float(tolerance)
        self.allowance = self.tolerance * float(getattr(task, "length_unit", 1.0))

    # ------------------------------------------------------------------ files

    def read(self, path: Path | str) -> RecordedDemonstration:
        """Read and validate one file (``.npz`` or ``.csv``)."""
        path = Path(path)
        name = str(path)
        if path.is_dir():
            raise DemonstrationFileError(f"{name}: is a directory, expected a .npz or .csv file")
        if not path.is_file():
            raise DemonstrationFileError(f"{name}: no such file")
        suffix = path.suffix.lower()
        if suffix == ".npz":
            states, actions, t, dt = self._npz(path, name)
            line = None
        elif suffix == ".csv":
            states, actions, t, dt = self._csv(path, name)
            line = 2  # the first data line
        else:
            raise DemonstrationFileError(f"{name}: unknown format {suffix or '(no suffix)'!r}; expected .npz or .csv")
        return self.from_arrays(states, actions, source=name, t=t, dt=dt, first_line=line)

    def _npz(self, path: Path, name: str):
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError) as exc:
            raise DemonstrationFileError(f"{name}: not a readable NPZ file ({exc})") from exc
        unknown = set(data) - {"states", "actions", "t", "dt"}
        if unknown:
            raise DemonstrationFileError(f"{name}: unknown arrays {sorted(unknown)} (allowed: states, actions, t, dt)")
        if "states" not in data:
            raise DemonstrationFileError(f"{name}: missing array 'states'")
        if sum(k in data for k in ("actions", "t", "dt")) != 1:
            raise DemonstrationFileError(f"{name}: needs exactly one of 'actions', 't' or 'dt' next to 'states'")
        dt = None
        if "dt" in data:
            if data["dt"].size != 1:
                raise DemonstrationFileError(f"{name}: 'dt' must be a scalar, got shape {data['dt'].shape}")
            dt = self._float(data["dt"].reshape(()), name, "dt")
        return data["states"], data.get("actions"), data.get("t"), dt

    def _csv(self, path: Path, name: str):
        try:
            text = path.read_bytes().decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise DemonstrationFileError(f"{name}: not UTF-8 text ({exc})") from exc
        except OSError as exc:
            raise DemonstrationFileError(f"{name}: cannot be read ({exc})") from exc
        rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
        if not rows:
            raise DemonstrationFileError(f"{name}: empty file (expected a header x0,..,u0,.. or t,x0,..)")
        header = [c.strip() for c in rows[0]]
        dx, du = self.task.state_dim, self.task.action_dim
        xs, us = [f"x{i}" for i in range(dx)], [f"u{i}" for i in range(du)]
        if header == xs + us:
            n_t = 0
        elif header == ["t"] + xs:
            n_t = 1
        else:
            raise DemonstrationFileError(
                f"{name}: line 1: header {','.join(header)!r} does not fit the task {self.task.name!r} "
                f"(Dx = {dx}, Du = {du}); expected {','.join(xs + us)!r} or {','.join(['t'] + xs)!r}")
        if len(rows) - 1 > MAX_SAMPLES:
            raise DemonstrationFileError(f"{name}: {len(rows) - 1} samples, more than the limit {MAX_SAMPLES}")
        values = np.empty((len(rows) - 1, len(header)))
        for i, row in enumerate(rows[1:]):
            if len(row) != len(header):
                raise DemonstrationFileError(
                    f"{name}: row {i} (line {i + 2}): {len(row)} values, the header has {len(header)}")
            for j, cell in enumerate(row):
                try:
                    values[i, j] = float(cell)
                except ValueError:
                    raise DemonstrationFileError(
                        f"{name}: row {i} (line {i + 2}), column {header[j]!r}: not a number: {cell!r}") from None
        if n_t:
            return values[:, 1:], None, values[:, 0], None
        return values[:, :dx], values[:, dx:], None, None

    @staticmethod
    def _float(value: Any, name: str, key: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise DemonstrationFileError(f"{name}: {key!r} must be a number, got {value!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise DemonstrationFileError(f"{name}: {key!r} must be finite and > 0, got {v!r}")
        return v

    # ------------------------------------------------------------------ arrays

    def from_arrays(self, states, actions=None, *, source: str = "<arrays>", t=None, dt: float | None = None,
                    first_line: int | None = None) -> RecordedDemonstration:
        """Validate ``states`` with ``actions`` (or times ``t`` / period ``dt``) against the task.

        Raises:
            DemonstrationFileError: any of the module's checks fails (naming ``source`` and the row).
        """
        task, name = self.task, source

        def where(i: int) -> str:
            return f"row {i}" + (f" (line {i + first_line})" if first_line is not None else "")

        def as_matrix(a, key: str, dim: int) -> np.ndarray:
            try:
                arr = np.asarray(a, dtype=float)
            except (TypeError, ValueError):
                raise DemonstrationFileError(f"{name}: {key} must be numbers") from None
            if arr.ndim == 1 and dim == 1:
                arr = arr[:, None]
            if arr.ndim != 2:
                raise DemonstrationFileError(f"{name}: {key} must be a (T, {dim}) array, got shape {arr.shape}")
            if arr.shape[1] != dim:
                raise DemonstrationFileError(
                    f"{name}: {key} have dimension {arr.shape[1]}, task {task.name!r} needs {dim}")
            if len(arr) > MAX_SAMPLES:
                raise DemonstrationFileError(f"{name}: {len(arr)} samples, more than the limit {MAX_SAMPLES}")
            bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
            if bad.size:
                raise DemonstrationFileError(f"{name}: {where(int(bad[0]))}: non-finite {key[:-1]} {arr[bad[0]].tolist()}")
            return arr

        x = as_matrix(states, "states", task.state_dim)
        if len(x) < 2:
            raise DemonstrationFileError(f"{name}: {len(x)} sample(s); a demonstration needs at least 2")
        derived = actions is None
        if actions is not None:
            u = as_matrix(actions, "actions", task.action_dim)
            if len(u) != len(x):
                raise DemonstrationFileError(f"{name}: {len(x)} states but {len(u)} actions")
            period = float(task.dt)
        else:
            if task.action_dim != task.state_dim:
                raise DemonstrationFileError(
                    f"{name}: task {task.name!r} has actions of dimension {task.action_dim} != states' "
                    f"{task.state_dim}; give the actions, finite differences only work for velocity actions")
            if t is not None:
                times = np.asarray(t, dtype=float).reshape(-1)
                if times.shape != (len(x),):
                    raise DemonstrationFileError(f"{name}: {times.size} times for {len(x)} states")
                bad = np.flatnonzero(~np.isfinite(times))
                if bad.size:
                    raise DemonstrationFileError(f"{name}: {where(int(bad[0]))}: non-finite time {float(times[bad[0]])!r}")
                step = np.diff(times)
                bad = np.flatnonzero(step <= 0)
                if bad.size:
                    i = int(bad[0]) + 1
                    raise DemonstrationFileError(
                        f"{name}: {where(i)}: time {float(times[i])!r} does not increase (previous {float(times[i - 1])!r})")
            else:
                if dt is None:
                    raise DemonstrationFileError(f"{name}: needs actions, times t or a period dt")
                step = np.full(len(x) - 1, float(dt))
            u = np.diff(x, axis=0) / step[:, None]
            u = np.vstack([u, u[-1:]])
            period = float(np.mean(step))
        self._check_extent(x, name)
        self._check_states(x, name, where)
        self._check_actions(u, name, where, derived)
        demo = Demonstration(states=x, actions=u, start=x[0], dt=period,
                             reached=bool(task.reached(x[-1])) if hasattr(task, "reached") else False,
                             info={"source": name, "derived_actions": derived})
        return RecordedDemonstration(demo, name, demonstration_hash(x, u), derived)

    def _tolerance_text(self) -> str:
        unit = float(getattr(self.task, "length_unit", 1.0))
        if unit == 1.0:
            return f"the tolerance {self.allowance:g}"
        return f"the tolerance {self.allowance:g} ({self.tolerance:g} x the task's length unit {unit:g})"

    def _check_extent(self, x: np.ndarray, name: str) -> None:
        """The path's bounding-box diagonal within a factor :attr:`EXTENT_RATIO` of the region's."""
        task = self.task
        if getattr(task, "kind", None) not in self.EXTENT_KINDS:
            return
        low, high = np.asarray(task.low, dtype=float), np.asarray(task.high, dtype=float)
        region = float(np.linalg.norm(high - low))
        path = float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))
        if path == 0.0 or region / self.EXTENT_RATIO <= path <= region * self.EXTENT_RATIO:
            return
        factor = 10.0 ** round(math.log10(max(path / region, region / path)))
        if path < region:
            guess = (f"the file looks like it is in a unit {factor:g}x larger than the task's "
                     f"(its numbers {factor:g}x too small, e.g. metres for a millimetre task)")
        else:
            guess = (f"the file looks like it is in a unit {factor:g}x smaller than the task's "
                     f"(its numbers {factor:g}x too large, e.g. millimetres for a metre task)")
        raise DemonstrationFileError(
            f"{name}: the path's extent {path:.4g} (diagonal of its bounding box) is "
            f"{'below 1/' if path < region else 'above '}{self.EXTENT_RATIO:g} x the region's {region:.4g}: {guess}")

    def _check_actions(self, u: np.ndarray, name: str, where, derived: bool) -> None:
        """Every ``|u_i|`` within the task's actuator limit (a rollout would clip it silently)."""
        limit = getattr(self.task, "action_limit", None)
        if limit is None:
            return
        limit = np.broadcast_to(np.asarray(limit, dtype=float), (u.shape[1],))
        over = np.abs(u) > (1.0 + self.ACTION_SLACK) * limit
        if not over.any():
            return
        i, j = (int(v) for v in np.argwhere(over)[0])
        what = "action (finite difference of the states)" if derived else "action"
        raise DemonstrationFileError(
            f"{name}: {where(i)}: {what} u{j} = {u[i, j]:.4g} exceeds the limit {limit[j]:.4g} of "
            f"{self.task.action_limit_name}; the largest |u_i| of the file is {float(np.max(np.abs(u))):.4g}, "
            f"and a rollout would clip it silently: {self.task.action_limit_hint}")

    def _check_states(self, x: np.ndarray, name: str, where) -> None:
        task, tol = self.task, self.allowance
        low, high = np.asarray(task.low, dtype=float), np.asarray(task.high, dtype=float)
        out = np.flatnonzero(np.any((x < low - tol) | (x > high + tol), axis=1))
        if out.size:
            i = int(out[0])
            raise DemonstrationFileError(
                f"{name}: {where(i)}: state {x[i].tolist()} is outside the region "
                f"[{low.tolist()}, {high.tolist()}] by more than {self._tolerance_text()}")
        clearance = _clearance(task)
        if clearance is not None and getattr(task, "obstacles", ()):
            c = np.asarray(clearance(x), dtype=float)
            inside = np.flatnonzero(c < -tol)
            if inside.size:
                i = int(inside[0])
                raise DemonstrationFileError(
                    f"{name}: {where(i)}: state {x[i].tolist()} is inside an obstacle "
                    f"(signed distance {c[i]:.4g} < -{tol:g}, {self._tolerance_text()})")


def _clearance(task: Any):
    """``X -> (N,)`` signed distances of states to the obstacles: the task's own ``clearance``, else its
    kind's world's ``state_clearance(task, X)`` (the Panda: the FCL world), else ``None``."""
    if callable(getattr(task, "clearance", None)):
        return task.clearance
    kind = getattr(task, "kind", None)
    if not isinstance(kind, str):
        return None
    from robot.registry import resolve, task_kind

    fn = getattr(resolve(task_kind(kind).world), "state_clearance", None)
    return (lambda X: fn(task, X)) if callable(fn) else None


def demonstration_files(path: Path | str) -> list[Path]:
    """The files of ``--demos PATH``: the file itself, or a folder's ``.npz``/``.csv`` files in name order."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in DEMO_SUFFIXES)
        if not files:
            raise DemonstrationFileError(f"{path}: folder holds no .npz or .csv files")
        return files
    if not path.exists():
        raise DemonstrationFileError(f"{path}: no such file or folder")
    return [path]


def read_demonstrations(paths: Iterable[Path | str] | Path | str, task: Any, tolerance: float = TOLERANCE,
                        known: dict[str, str] | None = None) -> list[RecordedDemonstration]:
    """Read and validate demonstration files (a file, a folder, or several of either).

    Args:
        tolerance: see :class:`DemonstrationReader` (a fraction of the task's length unit).
        known: ``digest -> where`` of demonstrations already held (e.g. a session's);
            a file with the same numbers is refused.

    Raises:
        DemonstrationFileError: a check of :class:`DemonstrationReader` fails, or two files
            (or a file and a ``known`` one) hold the same demonstration.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    reader = DemonstrationReader(task, tolerance)
    seen = dict(known or {})
    out = []
    for p in paths:
        for f in demonstration_files(p):
            rec = reader.read(f)
            if rec.digest in seen:
                raise DemonstrationFileError(f"{rec.source}: the same demonstration as {seen[rec.digest]}")
            seen[rec.digest] = rec.source
            out.append(rec)
    return out

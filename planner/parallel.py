"""Independent pieces of work on forked processes, in order: the one process pool of the project.

The planner's workers hold objects that cannot be pickled or shared between threads
(CasADi Callbacks, python-fcl objects, pinocchio data): a forked worker inherits its
own copy of them, so only the work items and the results cross the process boundary.
:func:`fork_map` is ``[fn(item) for item in items]``, computed by ``n_jobs`` forked
processes where that is possible and in this process otherwise; the results are the
same either way and in the same order (each worker runs the same code on the same
inputs).

Who uses it: the multi-start IPOPT runs (:class:`planner.multistart.MultiStartSolver`),
the planning model's rollouts split by starts, and the region-of-interest start draws'
inverse kinematics.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Sequence, TypeVar

import numpy as np

from models.errors import InvalidInputError, SolverError

__all__ = ["available_cores", "check_jobs", "chunks", "fork_map", "resolve_jobs"]

T = TypeVar("T")
R = TypeVar("R")

#: The function the forked workers apply (set in the parent just before the fork).
_FORKED: Callable | None = None


def available_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def check_jobs(n_jobs) -> int:
    """``n_jobs`` as an ``int >= 1``, else :class:`~models.errors.InvalidInputError`."""
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise InvalidInputError(f"n_jobs must be an integer >= 1, got {n_jobs!r}")
    return int(n_jobs)


def resolve_jobs(n_jobs) -> int:
    """``n_jobs`` checked by :func:`check_jobs`, or every available core when it is ``None``."""
    return available_cores() if n_jobs is None else check_jobs(n_jobs)


def chunks(n: int, parts: int) -> list[slice]:
    """``parts`` contiguous slices of ``range(n)`` as equal as possible (none empty; fewer when ``n < parts``)."""
    parts = max(1, min(int(parts), int(n)))
    edges = np.linspace(0, n, parts + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _apply(item):
    assert _FORKED is not None
    return _FORKED(item)


def fork_map(fn: Callable[[T], R], items: Sequence[T], n_jobs: int, *, what: str = "work items") -> list[R]:
    """``[fn(item) for item in items]`` on ``n_jobs`` forked processes (the module docstring).

    Args:
        fn: any callable (it is not pickled: the workers inherit it).
        items: picklable inputs; the results must be picklable too.
        n_jobs: processes; 1, a single item or a platform without ``fork`` run here.
        what: what the items are, for the error message.

    Raises:
        SolverError: a worker process died (the message says how to see the failing item).
    """
    items = list(items)
    n_jobs = min(check_jobs(n_jobs), len(items))
    if n_jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [fn(item) for item in items]
    global _FORKED
    previous, _FORKED = _FORKED, fn
    try:
        with ProcessPoolExecutor(n_jobs, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_apply, items))
    except BrokenProcessPool as exc:
        raise SolverError(f"a worker process died while computing {len(items)} {what} (n_jobs={n_jobs}); "
                          "rerun with n_jobs=1 to see the failing one") from exc
    finally:
        _FORKED = previous

"""``planner.parallel``: forked work in order, the same as in this process; the split and the checks."""

from __future__ import annotations

import os

import numpy as np
import pytest

from models.errors import InvalidInputError
from planner.parallel import available_cores, check_jobs, chunks, fork_map, resolve_jobs
from robot.demonstration import Outcomes


def test_fork_map_runs_in_other_processes_and_keeps_the_order():
    parent = os.getpid()
    out = fork_map(lambda x: (x * x, os.getpid()), list(range(9)), 3)
    assert [v for v, _ in out] == [x * x for x in range(9)]
    assert all(pid != parent for _, pid in out)  # forked, not run here
    here = fork_map(lambda x: (x * x, os.getpid()), list(range(9)), 1)
    assert [v for v, _ in here] == [v for v, _ in out] and {pid for _, pid in here} == {parent}
    assert fork_map(lambda x: x, [], 4) == []


def test_chunks_cover_the_range_contiguously():
    for n in (1, 2, 7, 40):
        for parts in (1, 2, 3, 8):
            cs = chunks(n, parts)
            assert len(cs) == min(n, parts)
            assert np.concatenate([np.arange(n)[c] for c in cs]).tolist() == list(range(n))
            assert all(c.stop > c.start for c in cs)


def test_bad_job_counts_are_named():
    assert check_jobs(np.int64(2)) == 2 and available_cores() >= 1
    assert resolve_jobs(None) == available_cores() and resolve_jobs(3) == 3
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InvalidInputError, match="n_jobs"):
            check_jobs(bad)
        with pytest.raises(InvalidInputError, match="n_jobs"):
            resolve_jobs(bad)


def test_outcomes_join_in_order_and_refuse_mismatched_batches():
    names = ("success", "collision")
    a = Outcomes(np.zeros((2, 2)), np.array([0, 1]), np.array([3, 4]), names, paths=(np.zeros((4, 2)), np.ones((5, 2))))
    b = Outcomes(np.ones((1, 2)), np.array([1]), np.array([2]), names, paths=(np.full((3, 2), 2.0),))
    ab = Outcomes.concatenate([a, b])
    assert ab.verdicts.tolist() == [0, 1, 1] and ab.steps.tolist() == [3, 4, 2] and ab.starts.shape == (3, 2)
    assert [p.shape[0] for p in ab.paths] == [4, 5, 3] and ab.configurations is None
    assert Outcomes.concatenate([a, Outcomes(b.starts, b.verdicts, b.steps, names)]).paths is None
    with pytest.raises(InvalidInputError, match="same verdict names"):
        Outcomes.concatenate([a, Outcomes(b.starts, b.verdicts, b.steps, ("success", "timeout"))])
    with pytest.raises(InvalidInputError, match="one or more"):
        Outcomes.concatenate([])

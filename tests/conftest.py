"""Test setup shared by every test module.

* The repository root is put on ``sys.path`` so ``pytest`` works without installing the package, and
  ``tests/`` so that the test modules in its sub-folders (one per package) import the shared helpers
  (``_finite_differences``, ``_references``).
* BLAS runs single-threaded: the models use many tiny matrices, for which thread start-up
  dominates (a BGMM fit is ~7x slower with two busy threads than with one).
* MuJoCo renders offscreen with EGL unless ``MUJOCO_GL`` says otherwise (set before any test
  module imports mujoco, so that it holds in every pytest-xdist worker, whichever tests it runs).
* ``policy_2d``: one fitted BGMM policy (Dx = 2, Du = 1) shared by the model tests.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # loads the BLAS libraries so they can be limited below
import pytest
import scipy.linalg  # noqa: F401  (same: scipy bundles its own BLAS)
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "tests"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

threadpool_limits(limits=1, user_api="blas")


@pytest.fixture(scope="session")
def smooth_data():
    """400 states in [-1, 1]², actions ``sin(2 x0) + x1/2`` plus noise 0.1 (Dx = 2, Du = 1)."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, (400, 2))
    U = np.sin(2.0 * X[:, :1]) + 0.5 * X[:, 1:] + 0.1 * rng.standard_normal((400, 1))
    return X, U


@pytest.fixture(scope="session")
def policy_2d(smooth_data):
    """A fitted :class:`models.BGMMPolicy` (6 components, one of them pruned)."""
    from models import BGMMPolicy

    return BGMMPolicy(6, random_state=0).fit(*smooth_data)

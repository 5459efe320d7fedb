"""The default of every model setting, in one place.

:class:`planner.loop.ActiveLearner`'s keyword defaults are these, and so are the fields of
``robot.session.SessionSettings`` and the flags of both command lines built from them. The module
imports nothing, so that building a command line's parser stays light (no numpy, no CasADi).
"""

from __future__ import annotations

__all__ = ["SEED", "N_QUERIES", "BATCH", "STOP_AT", "MAX_REPRODUCTION_ERROR", "BETA", "PRUNE_DOF", "TOLERANCE", "FIT_SEEDS"]

#: Seeds the BGMM, the planner and the strategy's draws.
SEED = 0
#: Queries the multi-start returns per round.
N_QUERIES = 3
#: Demonstrations per round of a simulated run.
BATCH = 1
#: The stopping rule's threshold on the monitor (the predicted success).
STOP_AT = 0.95
#: The stopping rule's bound on the reproduction error, in the world's length units (for the 2D kind a
#: fraction of the region's half extent: 0.05 is 5 %; :mod:`planner.fidelity`).
MAX_REPRODUCTION_ERROR = 0.05
#: Weight β of the region prior in the query problem (the worlds' ``query_problem(beta=...)``).
BETA = 1.0
#: BGMM initialisations per refit; the one whose executed policy the monitor predicts best is kept
#: (``planner.loop.ActiveLearner(fit_seeds=...)``; a task kind's ``defaults["fit_seeds"]`` overrides it).
FIT_SEEDS = 1
#: Whether a refit also tries a fit warm-started from the last kept fit (``ActiveLearner(fit_warm=...)``; a
#: task kind's ``defaults["fit_warm"]`` overrides it).
FIT_WARM = False
#: The BGMM's pruning threshold on the Wishart dof (``models.bgmm.BGMMPolicy(prune_dof=...)``).
PRUNE_DOF = 0.5
#: How far a recorded state may lie outside the region or inside an obstacle, in units of the task's
#: length unit.
TOLERANCE = 0.02

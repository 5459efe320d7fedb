"""Where a benchmark's numbers come from: the machine, the installed versions of the packages that move
them, the code's commit and the command (every result file records them)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

__all__ = ["PACKAGES", "provenance"]

#: The packages whose versions change results: the fits (numpy, scipy, scikit-learn), the IK and the query
#: optimiser (casadi's IPOPT: the Panda's held-out starts are IK solutions), the simulator, the arm's model
#: and its collision checks.
PACKAGES = ("numpy", "scipy", "scikit-learn", "casadi", "mujoco", "pin", "example-robot-data", "python-fcl")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def provenance(argv: list[str] | None = None, script: str | None = None) -> dict:
    """``command``, ``machine`` (platform, Python, usable cores, :data:`PACKAGES`' versions), ``date`` (UTC) and
    ``code`` (the git commit, with ``+changes`` when the work tree differs from it; ``None`` outside git)."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
        code = f"commit {commit}" + (" +changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        code = None
    script = os.path.relpath(script or sys.argv[0], Path.cwd())
    command = "python " + " ".join([script] + list(sys.argv[1:] if argv is None else argv))
    return {"command": command,
            "machine": {"platform": platform.platform(), "python": platform.python_version(),
                        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
                        "packages": {name: _version(name) for name in PACKAGES}},
            "date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "code": code}

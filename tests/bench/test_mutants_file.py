"""``bench/mutants.toml`` stays applicable: every mutant's snippet occurs exactly once in the file it mutates.

``bench/mutation_check.py`` refuses to run otherwise; this keeps a code change from silently
retiring a mutant (six had gone stale before this test: the FCL Jacobian's cross product and
second-body sign, the IK layer's tilt hold, the task-space action map, and two information-density
snippets that came to occur twice).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MUTANTS = tomllib.loads((ROOT / "bench" / "mutants.toml").read_text())["mutant"]


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m["name"] for m in MUTANTS])
def test_every_mutant_snippet_occurs_once(mutant):
    text = (ROOT / mutant["path"]).read_text()
    assert text.count(mutant["old"]) == 1, f"{mutant['name']}: snippet found {text.count(mutant['old'])} times in {mutant['path']}"
    assert mutant["new"] != mutant["old"]

"""Mutation check: do the tests catch deliberately wrong formulas?

Each mutant of ``bench/mutants.toml`` replaces one exact snippet of the source (a dropped
factor, a flipped sign, a scaled constant, a biased distance) in a temporary copy of the
tree, runs the tests that should see it, and records whether they fail. A mutant that passes them all
survives: the tests cannot tell that formula from the right one.

    python bench/mutation_check.py                 # every mutant (11 min on 2 cores, shared)
    python bench/mutation_check.py --only box_bias_x5,hess_sign
    python bench/mutation_check.py --list

Not part of the default test run. The copy is made from the files git tracks (plus
uncommitted edits), so the installed package (an editable install may point
elsewhere) is never what runs: the tests run with the copy as working directory and
first on ``PYTHONPATH``. Before the mutants, the same tests run on the unmutated copy
and must pass. Exit status 1 if any mutant survives.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MUTANTS_FILE = Path(__file__).with_name("mutants.toml")


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


def load_mutants(path: Path = MUTANTS_FILE) -> list[Mutant]:
    """The mutants of ``mutants.toml``; each with ``alone`` (or ``grid``) also once against that test only.

    The ``alone`` runs check that the test written for a formula catches its mutant by
    itself, not only some other test that runs before it.
    """
    spec = tomllib.loads(path.read_text())
    out, extra = [], []
    for e in spec["mutant"]:
        out.append(Mutant(e["name"], e["path"], e["old"], e["new"], tuple(spec["suites"][e["tests"]]), e["what"]))
        for key in ("alone", "grid"):
            if key in e:
                extra.append(Mutant(f"{e['name']}@{key}", e["path"], e["old"], e["new"], (e[key],),
                                    f"{e['what']} ({e[key].split('::')[-1]} alone)"))
    return out + extra


MUTANTS = load_mutants()


def _copy_tree(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _run(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[bool, str, float]:
    """``(passed, first failing test, seconds)`` of ``pytest -x`` on ``tests`` in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-rfE", "-m", "not slow", *tests]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"(timeout after {timeout:.0f} s)", time.perf_counter() - t0
    seconds = time.perf_counter() - t0
    if out.returncode == 0:
        return True, "", seconds
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out.stdout, flags=re.M)
    return False, failed[0] if failed else f"(pytest exit {out.returncode})", seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="comma-separated mutant names")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per test run")
    args = ap.parse_args(argv)
    mutants = MUTANTS
    if args.only:
        wanted = args.only.split(",")
        unknown = set(wanted) - {mu.name for mu in MUTANTS}
        if unknown:
            ap.error(f"unknown mutants: {sorted(unknown)}")
        mutants = [mu for mu in MUTANTS if mu.name in wanted]
    if args.list:
        for mu in mutants:
            print(f"{mu.name:30s} {mu.path:40s} {mu.what}")
        return 0

    with tempfile.TemporaryDirectory(prefix="mutation_check_") as tmp:
        tree = Path(tmp)
        _copy_tree(tree)
        for mu in mutants:  # every snippet must exist exactly once before anything runs
            n = (tree / mu.path).read_text().count(mu.old)
            if n != 1:
                print(f"mutant {mu.name}: snippet found {n} times in {mu.path}", file=sys.stderr)
                return 2
        suites = sorted({mu.tests for mu in mutants})
        for tests in suites:
            ok, failed, sec = _run(tree, tests, args.timeout)
            print(f"baseline {' '.join(tests)}: {'pass' if ok else 'FAIL ' + failed} ({sec:.0f} s)", flush=True)
            if not ok:
                return 2
        rows = []
        for mu in mutants:
            path = tree / mu.path
            original = path.read_text()
            path.write_text(original.replace(mu.old, mu.new))
            try:
                ok, failed, sec = _run(tree, mu.tests, args.timeout)
            finally:
                path.write_text(original)
            rows.append((mu, "MISSED" if ok else "caught", failed, sec))
            print(f"{mu.name:30s} {rows[-1][1]:7s} {failed} ({sec:.0f} s)", flush=True)

    print("\n| mutant | file | what | result | first failing test |")
    print("|---|---|---|---|---|")
    for mu, result, failed, _ in rows:
        print(f"| {mu.name} | {mu.path} | {mu.what} | {result} | {failed.replace('|', '/')} |")
    survived = [mu.name for mu, result, _, _ in rows if result == "MISSED"]
    print(f"\n{len(rows) - len(survived)} of {len(rows)} mutants caught; surviving: {', '.join(survived) or 'none'}")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())

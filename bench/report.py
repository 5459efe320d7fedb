#!/usr/bin/env python
"""docs/benchmarks.md from the committed result files: learning curves and any bench/results/*.json.

Reads every ``docs/figures/*.json`` and ``bench/results/*.json`` that git tracks (all of them
outside a git work tree):

* a **learning-curve file** (a ``rows`` list of per-round records with ``layout``, ``strategy``,
  ``seed``, ``n_demos`` and ``success``, as ``bench/learning_curves.py`` writes) becomes, per
  layout, held-out success by number of demonstrations for each strategy (mean ± SE over the
  seeds) and the paired difference of each strategy to ``random`` (mean ± SE of the per-seed
  differences over the seeds both ran);
* any other result file with a ``table`` or ``summary`` key becomes a table of it;
* anything else is listed with its scalar fields.

Each section says the command, the machine and the date where the file records them
(``command`` / ``args``, ``machine``, ``date``) and "not recorded" where it does not. The
output depends on the files only (no time of generation), so ``tests/test_docs.py`` can
regenerate it and compare.

    python bench/report.py            # writes docs/benchmarks.md
    python bench/report.py --check    # exit 1 if docs/benchmarks.md is out of date
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "benchmarks.md"
PATTERNS = ("docs/figures/*.json", "bench/results/*.json")
#: Row fields that make a file a learning-curve file.
CURVE_FIELDS = {"layout", "strategy", "seed", "n_demos", "success"}
#: ``bench/learning_curves.py`` arguments that are not part of what was measured.
_SKIP_ARGS = {"out", "figure", "sources"}
#: The default strategy of a task with a planning model, and the baseline.
DEFAULT_STRATEGY, BASELINE = "visits", "random"


# ----------------------------------------------------------------------------- reading

def result_files(root: Path = ROOT) -> list[Path]:
    """The result files, sorted: those git tracks when ``root`` is a work tree, else every match."""
    try:
        out = subprocess.run(["git", "-C", str(root), "ls-files", "--", *PATTERNS],
                             capture_output=True, text=True, check=True).stdout
        return sorted(root / line for line in out.splitlines() if line.strip())
    except (OSError, subprocess.CalledProcessError):
        return sorted(p for pattern in PATTERNS for p in root.glob(pattern))


def is_learning_curves(data) -> bool:
    rows = data.get("rows") if isinstance(data, dict) else None
    return isinstance(rows, list) and bool(rows) and all(isinstance(r, dict) and CURVE_FIELDS <= set(r) for r in rows)


def curves(rows: list[dict]) -> dict[str, dict[str, dict[int, dict[float, float]]]]:
    """``layout -> strategy -> seed -> {n_demos: success}`` (the last row wins for a repeated round)."""
    out: dict = {}
    for r in rows:
        if r["success"] is None:
            continue
        out.setdefault(r["layout"], {}).setdefault(r["strategy"], {}).setdefault(r["seed"], {})[
            float(r["n_demos"])] = float(r["success"])
    return out


def mean_se(values: list[float]) -> tuple[float, float, int]:
    """Mean, standard error (sample std with ddof 1 over √n; 0 for one value) and count."""
    n = len(values)
    mean = sum(values) / n
    se = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n) if n > 1 else 0.0
    return mean, se, n


def success_table(by_strategy: dict[str, dict[int, dict[float, float]]]) -> dict:
    """Per number of demonstrations: each strategy's ``(mean, se, n)`` and each paired difference to random."""
    strategies = strategy_order(by_strategy)
    demos = sorted({d for seeds in by_strategy.values() for per in seeds.values() for d in per})
    table = {}
    for d in demos:
        cells = {}
        for s in strategies:
            v = [per[d] for per in by_strategy[s].values() if d in per]
            cells[s] = mean_se(v) if v else None
        paired = {}
        if BASELINE in by_strategy:
            base = by_strategy[BASELINE]
            for s in strategies:
                if s == BASELINE:
                    continue
                diff = [per[d] - base[seed][d] for seed, per in sorted(by_strategy[s].items())
                        if d in per and seed in base and d in base[seed]]
                paired[s] = mean_se(diff) if diff else None
        table[d] = {"success": cells, "paired": paired}
    return table


def strategy_order(by_strategy: dict) -> list[str]:
    """The default first, then random, then the others by name."""
    first = [s for s in (DEFAULT_STRATEGY, BASELINE) if s in by_strategy]
    return first + sorted(set(by_strategy) - set(first))


# ----------------------------------------------------------------------------- provenance

def _clean(text: str) -> str:
    """A provenance string without the name of the work period it was written in."""
    cleaned = re.sub(r"\bsessions? [0-9]+(?:[–-][0-9]+)?(?: on)?:?\s*", "", text)
    return cleaned[:1].upper() + cleaned[1:] if cleaned != text else text


def command_of(data: dict) -> str | None:
    """The recorded command: ``command``, else ``bench/learning_curves.py`` rebuilt from ``args``."""
    if isinstance(data.get("command"), str):
        return data["command"]
    args = data.get("args")
    if isinstance(args, dict):
        parts = ["python bench/learning_curves.py"]
        for key, value in args.items():
            if key in _SKIP_ARGS or value in (None, "None", "False", False):
                continue
            flag = "--" + key.replace("_", "-")
            parts.append(flag if value in ("True", True) else f"{flag} {value}")
        return " ".join(parts)
    return None


def provenance(data: dict) -> list[str]:
    """Markdown lines: command, machine, date (each "not recorded" when absent), and any sources."""
    command = command_of(data) if isinstance(data, dict) else None
    lines = [f"- command: {'`' + command + '`' if command else 'not recorded'}"]
    for key in ("machine", "date"):
        value = data.get(key) if isinstance(data, dict) else None
        lines.append(f"- {key}: {value if value not in (None, '') else 'not recorded'}")
    sources = data.get("sources") if isinstance(data, dict) else None
    if isinstance(sources, list) and sources:
        items = [_clean(str(s)) for s in sources]
        if all(" " not in s for s in items):
            lines.append("- rows merged (`--from`) from: " + ", ".join(f"`{s}`" for s in items))
        else:
            lines += [f"- rows: {s}" for s in items]
    if isinstance(data, dict) and isinstance(data.get("seconds"), (int, float)):
        lines.append(f"- wall time of the run: {data['seconds']:.0f} s")
    return lines


# ----------------------------------------------------------------------------- rendering

def _cell(v, signed: bool = False) -> str:
    if v is None:
        return "–"
    mean, se, _ = v
    mean = 0.0 if abs(mean) < 0.005 else mean  # no "-0.00"
    return f"{mean:+.2f} ± {se:.2f}" if signed else f"{mean:.2f} ± {se:.2f}"


def _demos(d: float) -> str:
    return f"{d:.0f}" if float(d).is_integer() else f"{d:g}"


def render_success_table(by_strategy: dict, demos: list[float] | None = None) -> list[str]:
    """A markdown table: demos | each strategy | each strategy − random."""
    table = success_table(by_strategy)
    strategies = strategy_order(by_strategy)
    n_seeds = {s: len(by_strategy[s]) for s in strategies}
    others = [s for s in strategies if s != BASELINE] if BASELINE in by_strategy else []
    head = ["demos"] + [f"{s} ({n_seeds[s]} seeds)" for s in strategies] + [f"{s} − {BASELINE}" for s in others]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for d in (demos if demos is not None else list(table)):
        if d not in table:
            continue
        row = table[d]
        cells = [_demos(d)] + [_cell(row["success"][s]) for s in strategies]
        cells += [_cell(row["paired"].get(s), signed=True) for s in others]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render_curves(name: str, data: dict) -> list[str]:
    lines = [f"## `{name}`", ""] + provenance(data) + [""]
    for layout, by_strategy in curves(data["rows"]).items():
        lines += [f"### {layout}", "", "Held-out success (mean ± SE over seeds) by demonstrations; "
                  f"paired differences to {BASELINE} (mean ± SE over the seeds both ran).", ""]
        lines += render_success_table(by_strategy) + [""]
    return lines


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        return "`" + json.dumps(v, sort_keys=True) + "`"
    return str(v)


def render_table(table) -> list[str]:
    """A markdown table of a ``table`` / ``summary`` value of any of the usual shapes."""
    if isinstance(table, str):
        return table.strip().splitlines()
    if isinstance(table, list) and table and all(isinstance(r, dict) for r in table):
        cols = list(dict.fromkeys(k for r in table for k in r))
        rows = [[_fmt(r.get(c, "")) for c in cols] for r in table]
    elif isinstance(table, list) and table and all(isinstance(r, list) for r in table):
        cols, rows = [str(c) for c in table[0]], [[_fmt(c) for c in r] for r in table[1:]]
    elif isinstance(table, dict) and table and all(isinstance(v, dict) for v in table.values()):
        inner = list(dict.fromkeys(k for v in table.values() for k in v))
        cols = [""] + inner
        rows = [[str(k)] + [_fmt(v.get(c, "")) for c in inner] for k, v in table.items()]
    elif isinstance(table, dict):
        cols, rows = ["", "value"], [[str(k), _fmt(v)] for k, v in table.items()]
    else:
        return [_fmt(table)]
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)] + ["| " + " | ".join(r) + " |" for r in rows]


def render_other(name: str, data) -> list[str]:
    lines = [f"## `{name}`", ""]
    if isinstance(data, dict):
        lines += provenance(data) + [""]
        key = "table" if "table" in data else "summary" if "summary" in data else None
        if key:
            return lines + render_table(data[key]) + [""]
        scalars = {k: v for k, v in data.items() if not isinstance(v, (dict, list))
                   and k not in ("command", "machine", "date")}
        lines += [f"Fields: {', '.join(f'`{k}`' for k in data)}."] + [""]
        if scalars:
            lines += render_table(scalars) + [""]
        return lines
    if isinstance(data, list):
        keys = sorted({k for r in data if isinstance(r, dict) for k in r})
        what = f" with fields {', '.join(f'`{k}`' for k in keys)}" if keys else ""
        return lines + [f"A list of {len(data)} records{what} (a run's per-round history).", ""]
    return lines + [_fmt(data), ""]


def load(path: Path):
    return json.loads(path.read_text(encoding="utf-8"))


def report(root: Path = ROOT) -> str:
    """The text of docs/benchmarks.md for the result files under ``root``."""
    files = result_files(root)
    parts = ["# Benchmarks", "",
             "Generated by `python bench/report.py` from the committed result files; do not edit by hand "
             "(`tests/test_docs.py` fails when this page is out of date with them). Success is the "
             "fraction of a task's held-out starts from which the executed policy reaches the goal; the "
             "strategies of one seed share the initial demonstrations, the held-out starts and the BGMM's "
             "seed, so their paired differences remove most of the seed-to-seed spread. How a benchmark "
             "is run: `bench/learning_curves.py --help`.", ""]
    parts += ["Files: " + ", ".join(f"[`{p.relative_to(root)}`](#{_anchor(p.relative_to(root))})" for p in files), ""]
    for path in files:
        name = str(path.relative_to(root))
        data = load(path)
        parts += render_curves(name, data) if is_learning_curves(data) else render_other(name, data)
    return "\n".join(parts).rstrip() + "\n"


def _anchor(name) -> str:
    return re.sub(r"[^a-z0-9 _-]", "", str(name).lower()).replace(" ", "-")


# ----------------------------------------------------------------------------- the README's table

#: The README's current-results table: (label, file, the demonstrations shown).
README_ROWS = (
    ("2D reach2d", "docs/figures/learning_curves_default.json", "reach2d", (2, 5, 9, 13, 17)),
    ("2D corridor", "docs/figures/learning_curves_default.json", "reach2d_corridor", (2, 5, 9, 13, 17)),
    ("2D maze", "docs/figures/learning_curves_default.json", "reach2d_maze", (2, 5, 9, 13, 17)),
    ("Panda (task space)", "docs/figures/panda_learning_curves_default.json", "panda_box", (11, 14, 18, 22, 26)),
)


def readme_table(root: Path = ROOT) -> str:
    """Held-out success of the default strategy and of random, by demonstrations, for the README."""
    lines = [f"| task | demos | {DEFAULT_STRATEGY} | {BASELINE} | {DEFAULT_STRATEGY} − {BASELINE} (paired) |",
             "|---|---|---|---|---|"]
    for label, file, layout, demos in README_ROWS:
        by = curves(load(root / file)["rows"])[layout]
        table = success_table({s: by[s] for s in (DEFAULT_STRATEGY, BASELINE)})
        for d in demos:
            row = table[float(d)]
            lines.append(f"| {label} | {d} | {_cell(row['success'][DEFAULT_STRATEGY])} | "
                         f"{_cell(row['success'][BASELINE])} | {_cell(row['paired'][DEFAULT_STRATEGY], signed=True)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="exit 1 if docs/benchmarks.md is out of date")
    p.add_argument("--readme-table", action="store_true", help="print the README's results table")
    args = p.parse_args(argv)
    if args.readme_table:
        print(readme_table(), end="")
        return 0
    text = report()
    if args.check:
        current = OUT.read_text(encoding="utf-8") if OUT.is_file() else ""
        if current != text:
            print(f"{OUT.relative_to(ROOT)} is out of date: run python bench/report.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text, encoding="utf-8")
    print(f"written: {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Summarise a ``history.json`` of ``run_queries.py --strategy both --repeats R`` as a Markdown table.

Per round and strategy: success rate and H2(q), mean ± std over the repeats; then the
number of demonstrations each strategy needs to reach a success threshold (on the mean).

    python bench/summarize_history.py runs/reach2d-.../history.json [--threshold 0.9]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def summarise(history: list[dict], threshold: float = 0.9) -> str:
    strategies = sorted({r["strategy"] for r in history})
    rounds = sorted({r["iteration"] for r in history})
    head = "| round | demos | " + " | ".join(f"{s} success | {s} H2(q)" for s in strategies) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(strategies))]
    reached = {s: None for s in strategies}
    for it in rounds:
        cells, demos = [], None
        for s in strategies:
            rows = [r for r in history if r["strategy"] == s and r["iteration"] == it]
            sr = np.array([r["success_rate"] for r in rows])
            hq = np.array([r["q_entropy"] for r in rows])
            demos = rows[0]["n_demos"] if rows else demos
            cells.append(f"{sr.mean():.2f} ± {sr.std():.2f} | {hq.mean():.2f} ± {hq.std():.2f}")
            if reached[s] is None and len(sr) and sr.mean() >= threshold:
                reached[s] = rows[0]["n_demos"]
        lines.append(f"| {it} | {demos} | " + " | ".join(cells) + " |")
    n_rep = {s: len({r["seed"] for r in history if r["strategy"] == s}) for s in strategies}
    lines.append("")
    for s in strategies:
        got = f"{reached[s]} demonstrations" if reached[s] is not None else "not reached"
        lines.append(f"- {s} ({n_rep[s]} repeats): {threshold:.0%} mean success: {got}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("history", type=Path)
    p.add_argument("--threshold", type=float, default=0.9)
    args = p.parse_args()
    print(summarise(json.loads(args.history.read_text()), args.threshold))


if __name__ == "__main__":
    main()

"""The learning curves' target measures, from the rows of one or more runs (``.json`` or ``.jsonl``).

For one layout, a strategy ``S`` and a reference ``R`` (default ``random``), over the seeds both have:

* ``margin``: the paired difference ``S − R`` per seed, averaged over rounds ``first..last``, then its mean
  and SE over the seeds;
* ``per_round``: the paired mean and SE per round; ``behind_2se`` / ``behind_1se``: the rounds where the
  paired mean is below ``−2 SE`` (``−1 SE``);
* ``final``: ``S``'s mean ± SE at the last round, with its number of demonstrations;
* ``swing``: the mean absolute change of ``S``'s mean curve between consecutive rounds, against the mean SE
  of its rounds; ``worst_drop``: the largest single fall of one seed between consecutive rounds;
* ``below_start``: the seeds whose last round is below their round 0.

Run: ``python bench/lc_targets.py ROWS... --layout panda_wide --strategy visits [--against random]
[--first 3] [--last 15] [--where fit_warm=true] [--against-where fit_warm=false]`` (``--where`` keeps the
strategy's rows with that field value, ``--against-where`` the reference's (default: ``--where``'s), so that
one strategy under two settings can be compared; a row written before the field has its
:data:`lc_runs.ROW_DEFAULTS` value, e.g. ``fit_warm`` false).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lc_runs import read_rows, row_value  # noqa: E402
from lc_summary import check_paired  # noqa: E402

__all__ = ["curves", "measures", "main"]


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def curves(rows: list[dict], layout: str, strategy: str) -> dict[int, dict[int, float]]:
    """``seed -> round -> held-out success`` of one layout and strategy."""
    out: dict[int, dict[int, float]] = {}
    for r in rows:
        if r["layout"] == layout and r["strategy"] == strategy and r.get("success") is not None:
            out.setdefault(int(r["seed"]), {})[int(r["round"])] = float(r["success"])
    return out


def measures(rows: list[dict], layout: str, strategy: str, against: str = "random", first: int = 3,
             last: int | None = None, against_rows: list[dict] | None = None) -> dict:
    """The module docstring's measures of ``rows``' ``strategy`` against ``against_rows``' (default ``rows``)
    ``against`` (``ValueError`` when they share no complete seed, or are not paired)."""
    against_rows = rows if against_rows is None else against_rows
    check_paired([r | {"strategy": r["strategy"] + " (compared)"} for r in rows]
                 + [r | {"strategy": r["strategy"] + " (reference)"} for r in against_rows])
    a, b = curves(rows, layout, strategy), curves(against_rows, layout, against)
    if last is None:  # the runs' last round (a run still in progress lacks it and is left out)
        last = max((j for c in a.values() for j in c), default=0)
    seeds = sorted(s for s in set(a) & set(b) if all(j in a[s] and j in b[s] for j in range(0, last + 1)))
    if not seeds:
        raise ValueError(f"{layout}: no seed with rounds 0..{last} of both {strategy!r} and {against!r}")
    A = np.array([[a[s][j] for j in range(last + 1)] for s in seeds])
    B = np.array([[b[s][j] for j in range(last + 1)] for s in seeds])
    n = len(seeds)
    se = lambda v: float(np.std(v, ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0  # noqa: E731
    D = A - B
    per_round = [(float(D[:, j].mean()), se(D[:, j])) for j in range(last + 1)]
    window = D[:, first:last + 1].mean(axis=1)
    demos = sorted({int(r["n_demos"]) for r in rows if r["layout"] == layout and r["strategy"] == strategy
                    and int(r["round"]) == last})
    mean_curve = A.mean(axis=0)
    return {
        "layout": layout, "strategy": strategy, "against": against, "seeds": seeds, "rounds": [first, last],
        "margin": (float(window.mean()), se(window)),
        "per_round": per_round,
        "behind_2se": [j for j, (m, s) in enumerate(per_round) if m < -2 * s - 1e-12],
        "behind_1se": [j for j, (m, s) in enumerate(per_round) if m < -s - 1e-12],
        "start": (float(A[:, 0].mean()), se(A[:, 0])),
        "final": (float(A[:, last].mean()), se(A[:, last]), demos[0] if demos else None),
        "final_against": (float(B[:, last].mean()), se(B[:, last])),
        "swing": (float(np.abs(np.diff(mean_curve)).mean()), float(np.mean([se(A[:, j]) for j in range(last + 1)]))),
        "worst_drop": float(max(0.0, -np.diff(A, axis=1).min())),
        "below_start": [s for s, row in zip(seeds, A) if row[-1] < row[0]],
        "n_seeds": n,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rows", nargs="+", type=Path)
    p.add_argument("--layout", required=True)
    p.add_argument("--strategy", required=True)
    p.add_argument("--against", default="random")
    p.add_argument("--first", type=int, default=3)
    p.add_argument("--last", type=int, default=None)
    p.add_argument("--where", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--against-where", action="append", default=None, metavar="FIELD=VALUE")
    args = p.parse_args(argv)
    for cond in args.where + (args.against_where or []):
        if "=" not in cond or not cond.partition("=")[0]:
            p.error(f"--where / --against-where: {cond!r} is not FIELD=VALUE")
    missing = [str(path) for path in args.rows if not path.is_file()]
    if missing:
        p.error(f"no such file: {', '.join(missing)}")
    rows = [r for path in args.rows for r in read_rows(path)]

    def keep(rows, conds):
        for cond in conds:
            field, _, value = cond.partition("=")
            want = _value(value)
            rows = [r for r in rows if row_value(r, field) == want]
        return rows

    try:
        m = measures(keep(rows, args.where), args.layout, args.strategy, args.against, args.first, args.last,
                     keep(rows, args.where if args.against_where is None else args.against_where))
    except ValueError as exc:
        p.error(str(exc))
    f = lambda v: f"{v[0]:+.3f} ± {v[1]:.3f}"  # noqa: E731
    print(f"{m['layout']}: {m['strategy']} against {m['against']}, seeds {m['seeds']}, rounds {m['rounds'][0]}–{m['rounds'][1]}")
    print(f"  paired margin: {f(m['margin'])} ({m['margin'][0] / m['margin'][1]:.1f} SE)" if m["margin"][1] else
          f"  paired margin: {f(m['margin'])}")
    print(f"  rounds behind by > 2 SE: {m['behind_2se'] or 'none'}; by > 1 SE: {m['behind_1se'] or 'none'}"
          + "".join(f"; round {j}: {f(m['per_round'][j])}" for j in m["behind_1se"]))
    print(f"  round 0: {m['start'][0]:.2f} ± {m['start'][1]:.2f}; last round ({m['final'][2]} demonstrations): "
          f"{m['final'][0]:.2f} ± {m['final'][1]:.2f} ({m['against']} {m['final_against'][0]:.2f} ± {m['final_against'][1]:.2f})")
    print(f"  mean-curve swing {m['swing'][0]:.3f} against a mean SE of {m['swing'][1]:.3f}; worst single drop "
          f"{m['worst_drop']:.2f}; seeds ending below their round 0: {m['below_start'] or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The learning-curve benchmark's summary: success by demonstrations per layout and strategy, the paired
differences, the monitor's correlations, and the figure (``bench/learning_curves.py`` is the command)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lc_runs import LAYOUTS, STRATEGIES, row_value

def first_reaching(curve: np.ndarray, demos: np.ndarray, level: float) -> float:
    hit = np.flatnonzero(curve >= level)
    return float(demos[hit[0]]) if len(hit) else np.inf


def summarise(rows: list[dict], file=None) -> dict:
    """Per layout and strategy: mean ± SE per round, demos to 80/90 % (median), paired difference to random.

    Rows of both splits are summarised apart, as ``"<layout> [dev]"`` and ``"<layout> [test]"``.
    """
    file = file or sys.stdout
    check_paired(rows)
    if len(splits_of(rows)) > 1:
        rows = [r | {"layout": f"{r['layout']} [{r.get('split', 'dev')}]"} for r in rows]
    out: dict = {}
    layouts = sorted({r["layout"] for r in rows}, key=lambda l: (l not in LAYOUTS, LAYOUTS.index(l) if l in LAYOUTS else l))
    for layout in layouts:
        R = [r for r in rows if r["layout"] == layout]
        strategies = [s for s in STRATEGIES if any(r["strategy"] == s for r in R)]
        strategies += sorted({r["strategy"] for r in R} - set(strategies))
        curves, demos = {}, {}
        for s in strategies:
            seeds = sorted({r["seed"] for r in R if r["strategy"] == s})
            rounds = sorted({r["round"] for r in R if r["strategy"] == s})
            C = np.full((len(seeds), len(rounds)), np.nan)
            Dm = np.full((len(seeds), len(rounds)), np.nan)
            for r in R:
                if r["strategy"] == s:
                    C[seeds.index(r["seed"]), rounds.index(r["round"])] = r["success"]
                    Dm[seeds.index(r["seed"]), rounds.index(r["round"])] = r["n_demos"]
            curves[s], demos[s] = (seeds, C), Dm
        print(f"\n## {layout}: held-out success (mean ± SE over seeds) by demonstrations", file=file)
        n_rounds = max(c.shape[1] for _, c in curves.values())
        ref = demos[strategies[0]][0]
        head = "| demos | " + " | ".join(strategies) + " | " + " | ".join(
            f"{s} − random" for s in strategies if s != "random" and "random" in curves) + " |"
        print(head, file=file)
        print("|" + "---|" * (head.count("|") - 1), file=file)
        layout_out = {"strategies": {}, "paired_to_random": {}}
        for j in range(n_rounds):
            cells = []
            for s in strategies:
                C = curves[s][1]
                if j < C.shape[1]:
                    v = C[:, j]
                    cells.append(f"{np.nanmean(v):.2f} ± {np.nanstd(v, ddof=1) / np.sqrt(np.sum(~np.isnan(v))) if len(v) > 1 else 0:.2f}")
                else:
                    cells.append("–")
            for s in strategies:
                if s == "random" or "random" not in curves:
                    continue
                d = paired(curves[s], curves["random"], j)
                cells.append("–" if d is None else f"{d[0]:+.2f} ± {d[1]:.2f}")
            n_d = int(ref[j]) if j < len(ref) else "–"
            print(f"| {n_d} | " + " | ".join(cells) + " |", file=file)
        print(f"\n{layout}: demonstrations to reach 80 % / 90 % (median over seeds; mean curve in brackets)", file=file)
        for s in strategies:
            seeds, C = curves[s]
            D = demos[s]
            lv = {}
            for level in (0.8, 0.9):
                per_seed = [first_reaching(C[i], D[i], level) for i in range(len(seeds))]
                med = float(np.median(per_seed))
                mean_curve = first_reaching(np.nanmean(C, axis=0), D[0], level)
                lv[str(level)] = {"median": med, "mean_curve": mean_curve}
            fmt = lambda v: "not reached" if not np.isfinite(v) else f"{v:.0f}"  # noqa: E731
            print(f"  {s:<20} 80 %: {fmt(lv['0.8']['median'])} [{fmt(lv['0.8']['mean_curve'])}]   "
                  f"90 %: {fmt(lv['0.9']['median'])} [{fmt(lv['0.9']['mean_curve'])}]", file=file)
            layout_out["strategies"][s] = {"seeds": seeds, "success": C.tolist(), "n_demos": D.tolist(), "reach": lv}
        for s in strategies:
            if s != "random" and "random" in curves:
                layout_out["paired_to_random"][s] = [paired(curves[s], curves["random"], j) for j in range(n_rounds)]
        mon = [(r["predicted_success"], r["success"]) for r in R if r.get("predicted_success") is not None]
        if len(mon) > 2:
            m = np.array(mon)
            corr = float(np.corrcoef(m[:, 0], m[:, 1])[0, 1])
            layout_out["monitor_correlation"] = corr
            print(f"  monitor (predicted success) vs held-out success: Pearson r = {corr:.3f} over {len(m)} rounds", file=file)
        hq = [(r["q_entropy"], r["success"]) for r in R if r.get("q_entropy") is not None]
        if len(hq) > 2:
            m = np.array(hq)
            layout_out["q_entropy_correlation"] = float(np.corrcoef(m[:, 0], m[:, 1])[0, 1])
            print(f"  H2(q) vs held-out success: Pearson r = {layout_out['q_entropy_correlation']:.3f} over {len(m)} rounds",
                  file=file)
        out[layout] = layout_out
    return out


def check_paired(rows: list[dict]) -> None:
    """Refuse rows that claim to be paired but are not: the same layout, split, evaluator and seed must
    have the same held-out starts and initial demonstrations (``held_out_sha``, ``initial_sha``) in every
    strategy's run. A mismatch means runs of different code or package versions (the Panda's held-out
    starts come from IPOPT's IK solutions, which move with the solver's version).

    Raises:
        ValueError: naming the layout, the seed and the two strategies whose rows differ.
    """
    seen: dict = {}
    for r in rows:
        key = (r["layout"], row_value(r, "split"), r.get("evaluator"), json.dumps(r.get("mismatch"), sort_keys=True),
               r["seed"])
        for field in ("held_out_sha", "initial_sha"):
            if r.get(field) is None:
                continue
            first = seen.setdefault(key + (field,), (r[field], r["strategy"]))
            if first[0] != r[field]:
                raise ValueError(
                    f"{r['layout']} seed {r['seed']}: the rows of {first[1]!r} and {r['strategy']!r} have different "
                    f"{field} ({first[0]} and {r[field]}): they are not paired (runs of other code or package versions)")


def splits_of(rows: list[dict]) -> list[str]:
    """The splits of ``rows`` (a row without one is ``dev``)."""
    return sorted({row_value(r, "split") for r in rows})


def paired(a, b, j):
    """Mean and SE of the per-seed difference ``a - b`` at round ``j`` over the seeds both have."""
    (sa, Ca), (sb, Cb) = a, b
    common = sorted(set(sa) & set(sb))
    if j >= Ca.shape[1] or j >= Cb.shape[1] or not common:
        return None
    d = np.array([Ca[sa.index(s), j] - Cb[sb.index(s), j] for s in common])
    d = d[np.isfinite(d)]  # a run still in progress (--from a .jsonl) has no value yet
    if not len(d):
        return None
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    return (float(np.mean(d)), se)


def figure(summary: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layouts = list(summary)
    fig, axes = plt.subplots(1, len(layouts), figsize=(4.5 * len(layouts), 3.8), squeeze=False)
    for ax, layout in zip(axes[0], layouts):
        for s, d in summary[layout]["strategies"].items():
            C, D = np.array(d["success"]), np.array(d["n_demos"])
            m = np.nanmean(C, axis=0)
            se = np.nanstd(C, axis=0, ddof=1) / np.sqrt(len(C)) if len(C) > 1 else np.zeros_like(m)
            x = D[0]
            ls = ":" if s == "oracle" else "-"
            ax.plot(x, m, ls, label=s + (" (uses the teacher)" if s == "oracle" else ""))
            ax.fill_between(x, m - se, m + se, alpha=0.2)
        ax.axhline(0.9, color="k", lw=0.5, ls="--")
        ax.set_title(layout)
        ax.set_xlabel("demonstrations")
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("held-out success")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

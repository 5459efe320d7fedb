"""The LASA benchmark's summaries (:mod:`lasa`): per-shape means, its targets, the markdown table, the
rollouts' figure and the comparison of two runs (the task in mm and in m)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["OURS", "compare", "figure", "shape_means", "table", "targets"]


def shape_means(rows: list[dict]) -> dict:
    """``{shape: {method: {metric: mean over the shape's rollouts}}}``."""
    out: dict = {}
    for r in rows:
        out.setdefault(r["shape"], {}).setdefault(r["method"], []).append(r)
    keys = ("dtw", "closest", "swept_area", "final", "reached", "fit_s", "rollout_s", "n_components")
    return {s: {m: {k: float(np.mean([r[k] for r in rs])) for k in keys} | {"n": len(rs)} for m, rs in ms.items()}
            for s, ms in out.items()}


def targets(means: dict, rows: list[dict], n_shapes_total: int = 30) -> dict:
    """The benchmark's targets, evaluated on the shapes run (the 24-of-30 rule scaled to their number)."""
    ratios = {s: m["executed"]["dtw"] / m["gmr"]["dtw"] for s, m in means.items()}
    wins = sum(r <= 1.0 for r in ratios.values())
    need = math.ceil(24 / n_shapes_total * len(ratios))
    executed = [r for r in rows if r["method"] == "executed"]
    reached = sum(r["reached"] for r in executed)
    median = float(np.median(list(ratios.values())))
    return {
        "dtw_wins": {"value": f"{wins} of {len(ratios)}", "need": f">= {need}", "met": wins >= need},
        "dtw_median_ratio": {"value": round(median, 3), "need": "<= 1.0", "met": median <= 1.0},
        "executed_reached": {"value": f"{reached} of {len(executed)}", "need": "all",
                             "met": reached == len(executed)},
    }


def table(means: dict, unit: str, timing: bool = True) -> str:
    """The markdown table of the per-shape means (mm; DTW ratio = executed / gmr; ``timing``: the fit times'
    columns)."""
    head = ("| shape | K | DTW exec | DTW bgmm | DTW gmr | exec/gmr | closest exec | closest gmr | "
            "final exec | reached exec | reached bgmm | reached gmr | fit s ours | fit s gmr |")
    if not timing:
        head = head.rsplit(" fit s ours", 1)[0]
    lines = [f"Task written in {unit}; every length in mm.", "", head, "|" + "---|" * head[1:].count("|")]
    for s, m in means.items():
        e, b, g = m["executed"], m["bgmm"], m["gmr"]

        def frac(x):
            return f"{round(x['reached'] * x['n'])}/{x['n']}"

        times = f" {e['fit_s']:.1f} | {g['fit_s']:.1f} |" if timing else ""
        lines.append(f"| {s} | {e['n_components']:.1f} | {e['dtw']:.2f} | {b['dtw']:.2f} | {g['dtw']:.2f} | "
                     f"{e['dtw'] / g['dtw']:.2f} | {e['closest']:.2f} | {g['closest']:.2f} | {e['final']:.2f} | "
                     f"{frac(e)} | {frac(b)} | {frac(g)} |{times}")
    cols = [np.mean([m[a][k] for m in means.values()]) for a, k in
            (("executed", "dtw"), ("bgmm", "dtw"), ("gmr", "dtw"))]
    ratio = np.median([m["executed"]["dtw"] / m["gmr"]["dtw"] for m in means.values()])
    lines.append(f"| mean | | {cols[0]:.2f} | {cols[1]:.2f} | {cols[2]:.2f} | {ratio:.2f} (median) |"
                 + " |" * (head[1:].count("|") - 6))
    return "\n".join(lines)


def figure(groups: dict[str, list[dict]], path: Path) -> None:
    """Rollouts from the held-out starts over the demonstrations: one panel per shape, one block of rows per
    entry of ``groups`` (``unit -> run_shape results``; the unit is in the titles when there are several)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(r) for r in groups.values())
    cols = min(n, 6)
    block = math.ceil(n / cols)
    rows = block * len(groups)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows + 0.4), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    colors = {"executed": "tab:blue", "bgmm": "tab:orange", "gmr": "tab:green"}
    for g, (unit, results) in enumerate(groups.items()):
        for k, res in enumerate(results):
            ax = axes[g * block + k // cols, k % cols]
            ax.axis("on")
            for p in res["train_plot"]:
                ax.plot(p[:, 0], p[:, 1], color="0.75", lw=1.5)
            for p in res["paths"]:
                ax.plot(p["states"][:, 0], p["states"][:, 1], color=colors[p["method"]], lw=0.9)
            ax.plot([0], [0], "k*", ms=6)
            label = f" (task in {unit})" if len(groups) > 1 else ""
            ax.set_title(res["rows"][0]["shape"] + label, fontsize=8)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
    handles = [plt.Line2D([], [], color="0.75", label="human demonstrations")] + [
        plt.Line2D([], [], color=c, label=m) for m, c in colors.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0.4 / (2.6 * rows + 0.4), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: The methods of this tool, which the unit comparison holds to the same numbers (gmr, the peer, is fit in
#: millimetres in both runs; its Euler paths differ by rounding where they diverge).
OURS = ("executed", "bgmm")


def compare(a: list[dict], b: list[dict], methods=OURS) -> dict:
    """Largest relative difference of each metric between two runs' rows (same order) of ``methods``,
    and how many rollouts' goal verdicts differ."""
    keys = ("dtw", "closest", "swept_area", "final")
    pairs = [(x, y) for x, y in zip(a, b) if x["method"] in methods]
    worst = {k: max(abs(x[k] - y[k]) / max(abs(x[k]), 1e-12) for x, y in pairs) for k in keys}
    reached = sum(x["reached"] != y["reached"] for x, y in pairs)
    return {"methods": list(methods), "max_relative_difference": worst, "reached_differs": reached}

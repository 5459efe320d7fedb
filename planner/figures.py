"""Figures of the paper, drawn with matplotlib (Agg, PNG): uncertainty maps, target and q, entropies, rollouts."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from models.entropy import renyi2

__all__ = ["uncertainty_maps", "target_map", "entropy_curves", "rollout_figure", "grid"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def grid(low, high, n: int = 120) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dense ``n × n`` grid over a 2-D box: ``(xx, yy, points (n², 2))``."""
    xs = np.linspace(low[0], high[0], n)
    ys = np.linspace(low[1], high[1], n)
    xx, yy = np.meshgrid(xs, ys)
    return xx, yy, np.column_stack([xx.ravel(), yy.ravel()])


def _draw_task(ax, task, demos=(), queries=()) -> None:
    from matplotlib.patches import Rectangle

    for o in task.obstacles:
        c, h = np.asarray(o.center), np.asarray(o.half_size)
        ax.add_patch(Rectangle(c - h, 2 * h[0], 2 * h[1], fill=True, fc="0.85", ec="k", ls="--", lw=1.0, zorder=3))
    g = task.goal_position
    ax.plot(*g, marker="*", ms=12, color="gold", mec="k", zorder=5)
    ax.annotate("G", g, xytext=(4, 4), textcoords="offset points", zorder=5)
    for d in demos:
        ax.plot(d.states[:, 0], d.states[:, 1], color="tab:red", lw=1.2, zorder=4)
        ax.plot(*d.states[0], marker="x", color="tab:red", ms=7, zorder=4)
    for i, q in enumerate(queries):
        ax.plot(*q, marker="o", color="white", mec="k", ms=9, zorder=6)
        ax.annotate(str(i + 1), q, ha="center", va="center", fontsize=6, zorder=7)
    ax.set_xlim(task.low[0], task.high[0])
    ax.set_ylim(task.low[1], task.high[1])
    ax.set_aspect("equal")


def uncertainty_maps(policy, task, demos, path: str | Path, n: int = 120) -> Path:
    """Fig. 3a–c: ``H2`` of the total, aleatoric and epistemic policy over the region."""
    plt = _plt()
    xx, yy, pts = grid(task.low, task.high, n)
    cond = policy.condition(pts)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, part in zip(axes, ("total", "aleatoric", "epistemic")):
        h = renyi2(cond.moment_matched(part)).reshape(xx.shape)
        im = ax.pcolormesh(xx, yy, h, shading="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, fraction=0.046)
        _draw_task(ax, task, demos)
        ax.set_title(f"{part} uncertainty  H2(p(u|x))")
    return _save(fig, path)


def target_map(target, q, task, path: str | Path, queries: Sequence = (), n: int = 120) -> Path:
    """Fig. 3d: the information-density target with the ``q`` components as 1-σ ellipses."""
    from matplotlib.patches import Ellipse

    plt = _plt()
    xx, yy, pts = grid(task.low, task.high, n)
    vals = target.evaluate(pts).reshape(xx.shape)
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    im = ax.pcolormesh(xx, yy, vals, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, fraction=0.046, label="log p̃(x)")
    wmax = float(np.max(q.weights))
    for w, m, c in zip(q.weights, q.means, q.covariances):
        vals_, vecs = np.linalg.eigh(c)
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        e = Ellipse(m, 2 * np.sqrt(vals_[1]), 2 * np.sqrt(vals_[0]), angle=angle, fill=False, ec="w", lw=2.0,
                    alpha=float(0.15 + 0.85 * w / wmax), zorder=6)
        ax.add_patch(e)
    _draw_task(ax, task, queries=queries)
    ax.set_title("information density and q(x)")
    return _save(fig, path)


def entropy_curves(histories: dict[str, list[list[dict]]], path: str | Path) -> Path:
    """Fig. 4: ``H2(q)``, the marginal's ``H2`` and the success rate over rounds, mean ± std per strategy.

    Args:
        histories: ``{strategy: [records of repeat 1, records of repeat 2, ...]}``.
    """
    plt = _plt()
    keys = ("q_entropy", "marginal_entropy", "success_rate")
    titles = ("H2(q): remaining uncertainty", "H2 of the BGMM marginal p(x)", "PoE success rate (held-out)")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for strategy, runs in histories.items():
        n = min(len(r) for r in runs)
        for ax, key in zip(axes, keys):
            vals = np.array([[rec[key] for rec in r[:n]] for r in runs], dtype=float)
            it = np.arange(n)
            mean, std = vals.mean(axis=0), vals.std(axis=0)
            ax.errorbar(it, mean, yerr=std if len(runs) > 1 else None, marker="o", ms=3, capsize=3, label=strategy)
    for ax, title in zip(axes, titles):
        ax.set_title(title)
        ax.set_xlabel("active-learning iteration")
        ax.grid(alpha=0.3)
    axes[0].legend()
    return _save(fig, path)


def rollout_figure(world, policies: dict, starts, path: str | Path, queries=()) -> Path:
    """Fig. 5: rollouts from a few test starts for each named policy (e.g. before / after).

    Args:
        policies: ``{name: (policy, demonstrations it was fitted on)}``; the panel
            whose name starts with "after" also numbers the ``queries``.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(policies), figsize=(5 * len(policies), 4.6), squeeze=False)
    for ax, (name, (pol, demos)) in zip(axes[0], policies.items()):
        _draw_task(ax, world.task, demos, queries if name.startswith("after") else ())
        ok = 0
        for s in starts:
            r = world.rollout(pol, s)
            ok += r.success
            ax.plot(r.states[:, 0], r.states[:, 1], lw=1.3, color="tab:green" if r.success else "tab:purple")
            ax.plot(*s, marker="o", ms=4, color="k")
        ax.set_title(f"{name}: {ok}/{len(starts)} reach the goal")
    return _save(fig, path)

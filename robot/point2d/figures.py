"""Figures of the 2D task (the paper's Fig. 3 and 5): uncertainty maps, target and q, rollouts."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from models.bgmm import BGMMPolicy
from models.entropy import renyi2
from models.poe import ProductOfExperts
from planner.figures import grid, pyplot, save_figure

__all__ = ["predicted_rollouts", "query_figure", "rollout_figure", "run_figures", "target_map", "uncertainty_maps"]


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
    plt = pyplot()
    xx, yy, pts = grid(task.low, task.high, n)
    cond = policy.condition(pts)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, part in zip(axes, ("total", "aleatoric", "epistemic")):
        h = renyi2(cond.moment_matched(part)).reshape(xx.shape)
        im = ax.pcolormesh(xx, yy, h, shading="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, fraction=0.046)
        _draw_task(ax, task, demos)
        ax.set_title(f"{part} uncertainty  H2(p(u|x))")
    return save_figure(fig, path)


def predicted_rollouts(learner, starts) -> tuple[list[np.ndarray], np.ndarray]:
    """The executed policy's (``learner.poe``) mean-action paths from ``starts`` and whether each reaches the goal.

    With the learner's planning model (:meth:`robot.point2d.planning_model.PointPlanningModel.simulate`,
    closed form, no simulator) when it has one, else MuJoCo rollouts of the world.

    Returns:
        ``(paths, success)``: one ``(T_i + 1, 2)`` array per start, and the ``(N,)`` mask of successes.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 2)
    if len(starts) == 0:
        return [], np.zeros(0, dtype=bool)
    model = getattr(learner, "model", None)
    if callable(getattr(model, "simulate", None)):
        out = model.simulate(learner.poe, starts, record=True)
        if out.paths is not None:
            return list(out.paths), np.asarray(out.success)
    runs = [learner.world.rollout(learner.poe, s) for s in starts]
    return [r.states for r in runs], np.array([bool(r.success) for r in runs])


def query_figure(learner, queries, path: str | Path, n: int = 120) -> Path:
    """The teacher's picture: the numbered next queries, the demonstrations and what the robot would do now.

    Over the epistemic ``H2`` map: the demonstrations (red), the executed policy's predicted rollouts
    (:func:`predicted_rollouts`) from each demonstration's start and from each query (green: reaches the
    goal, purple dashed: does not), and the queries numbered ``1..k`` in the order given (markers with
    ``gid="query"``). Drawn in the coordinates of ``learner.world.task`` and ``queries`` (the world's
    units), the axes labelled in the task file's (:attr:`robot.units.LengthUnit.length`).

    Args:
        learner: an :class:`~planner.loop.ActiveLearner` on a 2D world (its policy and demonstrations).
        queries: ``(k, 2)`` the queries, in the order the teacher should serve them (exactly those drawn).
    """
    from matplotlib.lines import Line2D

    plt = pyplot()
    task = learner.world.task
    queries = np.asarray(queries, dtype=float).reshape(-1, 2)
    xx, yy, pts = grid(task.low, task.high, n)
    h = renyi2(learner.policy.condition(pts).moment_matched("epistemic")).reshape(xx.shape)
    fig, ax = plt.subplots(figsize=(5.6, 5.4))
    im = ax.pcolormesh(xx, yy, h, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, fraction=0.046, label="epistemic H2(p(u|x))")
    _draw_task(ax, task, learner.demonstrations)
    starts = np.vstack([np.asarray([d.states[0] for d in learner.demonstrations]).reshape(-1, 2), queries])
    paths, success = predicted_rollouts(learner, starts)
    for p, ok in zip(paths, success):
        ax.plot(p[:, 0], p[:, 1], lw=1.1, zorder=4.5, color="tab:green" if ok else "tab:purple",
                ls="-" if ok else "--")
        if not ok:
            ax.plot(*p[-1], marker="x", ms=5, color="tab:purple", zorder=4.5)
    for i, q in enumerate(queries):
        ax.plot(*q, marker="o", color="white", mec="k", ms=11, zorder=6, gid="query")
        ax.annotate(str(i + 1), q, ha="center", va="center", fontsize=7, fontweight="bold", zorder=7)
    handles = [
        Line2D([], [], color="tab:red", lw=1.2, marker="x", label="demonstration"),
        Line2D([], [], color="tab:green", lw=1.1, label="robot now: reaches the goal"),
        Line2D([], [], color="tab:purple", lw=1.1, ls="--", marker="x", label="robot now: fails"),
        Line2D([], [], color="white", mec="k", marker="o", ls="", ms=8, label="next start (numbered)"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=2, fontsize=7, frameon=False)
    n_ok = int(np.sum(success[len(starts) - len(queries):]))
    unit = getattr(getattr(learner.world, "units", None), "length", 1.0)
    if unit != 1.0:  # drawn in the world's units, labelled in the task file's
        from matplotlib.ticker import FuncFormatter, MaxNLocator

        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            axis.set_ticks(MaxNLocator(6).tick_values(lim[0] * unit, lim[1] * unit) / unit)
            axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v * unit:.4g}"))
        ax.set_xlim(*(np.asarray(task.low[:1].tolist() + task.high[:1].tolist())))
        ax.set_ylim(task.low[1], task.high[1])
    ax.set_title(f"demonstrate next from the {len(queries)} numbered start(s)\n"
                 f"{len(learner.demonstrations)} demos so far; the robot now reaches the goal "
                 f"from {n_ok} of the {len(queries)}", fontsize=8)
    return save_figure(fig, path)


def target_map(target, q, task, path: str | Path, queries: Sequence = (), n: int = 120) -> Path:
    """Fig. 3d: the information-density target with the ``q`` components as 1-σ ellipses."""
    from matplotlib.patches import Ellipse

    plt = pyplot()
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
    return save_figure(fig, path)


def rollout_figure(world, policies: dict, starts, path: str | Path, queries=()) -> Path:
    """Fig. 5: rollouts from a few test starts for each named policy (e.g. before / after).

    Args:
        policies: ``{name: (policy, demonstrations it was fitted on)}``; the panel
            whose name starts with "after" also numbers the ``queries``.
    """
    plt = pyplot()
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
    return save_figure(fig, path)


def run_figures(learners: dict, out: Path) -> list[Path]:
    """The 2D figures of a run, from its first learner: uncertainty maps, target and q, rollouts.

    Args:
        learners: ``(strategy, seed) → ActiveLearner`` on a 2D world.
        out: output folder.

    Returns:
        ``uncertainty_maps.png``, ``target_q.png`` (when the run planned) and ``rollouts.png`` (the
        rollouts of the policy fitted on the initial demonstrations and of the
        final one, when the learner was given demonstrations).
    """
    out = Path(out)
    learner = next(iter(learners.values()))
    task = learner.world.task
    n_init = len(learner.world.initial_starts())
    paths = [uncertainty_maps(learner.policy, task, learner.demonstrations, out / "uncertainty_maps.png")]
    if learner.results:  # the query planner's target and q, where the run planned
        paths.append(
            target_map(
                learner.planner.target, learner.results[-1].q, task, out / "target_q.png",
                queries=[q.x for q in learner.results[-1].queries],
            )
        )
    starts = learner.world.held_out_starts()[:6]
    policies = {"after (PoE)": (learner.poe, learner.demonstrations)}
    if learner.demonstrated_from:
        initial = learner.demonstrations[:n_init]
        before = BGMMPolicy(learner.policy.n_components, random_state=learner.seed).fit(
            np.concatenate([dm.states for dm in initial]), np.concatenate([dm.actions for dm in initial])
        )
        policies = {"before (PoE)": (ProductOfExperts(before, learner.tracker, goal_ball=learner.goal_ball), initial)} | policies
    paths.append(
        rollout_figure(
            learner.world, policies, starts, out / "rollouts.png", queries=learner.demonstrated_from,
        )
    )
    return paths

#!/usr/bin/env python
"""Learning curves of the query strategies on the 2D layouts, with paired seeds.

Every (layout, strategy, seed) run starts from the task's initial demonstrations,
is evaluated on the same held-out starts (``--held-out`` drawn once per layout
with a fixed seed) and fits its BGMM with random_state = seed, so strategies
differ only in where they ask.

A layout is a built-in task name, a task file, or a generated random layout:
``genN`` (``gen:A-B`` for ``genA .. genB``, ``gen:N`` for ``genN``) is
:func:`robot.point2d.layouts.generate_layout` of seed ``N``, drawn here, deterministically from
the seed alone, by the rules of that module (so layouts never used for choosing defaults
can be run by name).

``--split`` chooses the held-out starts' seed: ``dev`` (``HELD_OUT_SEED``, the starts
defaults are chosen on) or ``test`` (``TEST_SEED``: other draws, disjoint from the dev and
the oracle's validation starts, for reporting). Every row records its ``split``; rows
without one (written before the field) are ``dev``, and ``--resume`` keeps a run only
of the same split. Each round is appended to ``<out>.jsonl`` as it
finishes; the summary goes to ``<out>.json`` and the figure to ``--figure``.

The ``oracle`` row is a reference that *uses the teacher*: each round it
demonstrates from ``--oracle-candidates`` random starts, refits on each, and
keeps the one with the best success on validation starts (drawn with another
seed, disjoint from the held-out ones). No strategy of the tool does this.

On the Panda held-out success is judged by the world's own MuJoCo rollouts from
the task's held-out starts (``[held_out]`` in the task file; ``--held-out`` and
``--evaluator`` then do not apply), and the oracle is not available.

Held-out success on the 2D layouts is judged by the planning model (``--evaluator model``, the
point dynamics and rectangles in closed form; ``tests/robot/point2d/test_planning_model.py``
pins its agreement with MuJoCo) or by MuJoCo rollouts (``--evaluator mujoco``,
~15x slower). Strategies never see the held-out starts or the evaluator.

``--mismatch`` (2D) gives the simulated world its own ``[simulator]`` dynamics (servo rate,
actuator gain, actuation noise as a fraction of the speed limit): MuJoCo, the teacher and the
model evaluator (:meth:`~robot.point2d.planning_model.PointPlanningModel.of_simulator`, the same
noise per start as MuJoCo) live in it, while the strategies, the monitor and the stabiliser's
choice plan with the nominal planning model (``[dynamics]``, no gain, no noise). Under a
mismatch the evaluator is therefore a different world from the strategies' model whichever
``--evaluator``; without one, ``--evaluator model`` judges by the strategies' own model.

The runs go to ``--backend local`` (``--jobs`` forked processes, the default) or
``--backend ray`` (each run a Ray task: a local Ray started here, or the cluster at
``--address``; ``bench/sweep_backends.py``, ``docs/sweeps.md``). Either way this
process appends every round to ``<out>.jsonl`` as it arrives, so ``--resume``
picks up a sweep killed on one backend on the other; one progress bar counts the
sweep's rounds, and a failed run is reported while the others go on (exit 1).

    python bench/learning_curves.py                               # full: 3 layouts x 10 seeds x 15 rounds
    python bench/learning_curves.py --backend ray --address auto  # the same on a Ray cluster
    python bench/learning_curves.py --seeds 2 --rounds 2 --strategies visits,random     # reduced (CI)
    python bench/learning_curves.py --layouts gen:0-4 --split test                   # generated layouts, test starts
    python bench/learning_curves.py --from a.json b.json --out merged               # one table and figure of several runs
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Iterator  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "bench"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from sweep_backends import BACKENDS, RoundFinished, RunFailed, SweepBackend, make_backend  # noqa: E402

#: The environment of every run's process on any backend (the same as this one's).
WORKER_ENV = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MUJOCO_GL")}

LAYOUTS = ("reach2d", "reach2d_corridor", "reach2d_maze")
STRATEGIES = ("visits", "paper", "random", "oracle")
HELD_OUT_SEED, VALIDATION_SEED, TEST_SEED = 1000, 2000, 3000
#: ``--split`` -> the held-out starts' seed (dev: where defaults are chosen; test: where they are reported).
SPLITS = {"dev": HELD_OUT_SEED, "test": TEST_SEED}


def expand_layouts(spec: str) -> list[str]:
    """``--layouts``'s names: ``"reach2d,gen:0-2,gen7"`` -> ``["reach2d", "gen0", "gen1", "gen2", "gen7"]``.

    Raises:
        InvalidInputError: a ``gen:`` item is not ``gen:N`` or ``gen:A-B``.
    """
    from robot.point2d.layouts import layout_name, parse_seeds

    out: list[str] = []
    for item in filter(None, (i.strip() for i in spec.split(","))):
        out += [layout_name(n) for n in parse_seeds(item[4:])] if item.startswith("gen:") else [item]
    return out


def generated_seed(name: str) -> int | None:
    """The seed of a generated layout's name (``gen3`` -> 3), else ``None``."""
    from robot.point2d.layouts import PREFIX

    rest = name[len(PREFIX):] if name.startswith(PREFIX) else ""
    return int(rest) if rest.isdigit() and str(int(rest)) == rest else None


def load_layout(name: str, table: dict | None = None):
    """The task of a layout: ``table`` (a task's ``to_dict``) when given, a generated layout's by
    its seed, else :func:`robot.tasks.load_task` of the name or file."""
    from robot.tasks import load_task
    from robot.tasks.loader import task_from_dict

    if table is not None:
        return task_from_dict(table, name)
    seed = generated_seed(name)
    if seed is not None:
        from robot.point2d.layouts import generate_layout

        return generate_layout(seed)
    return load_task(name)


def parse_mismatch(parser, spec: str | None) -> dict | None:
    """``--mismatch``'s ``key=value`` pairs as a ``[simulator]`` table (checked by the task parser)."""
    if not spec:
        return None
    out = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            parser.error(f"--mismatch: {item!r} is not KEY=NUMBER")
    from robot.errors import TaskError
    from robot.point2d.task_file import Point2DParser as _Parser

    try:
        _Parser("--mismatch").simulator(out, 1.0)
    except TaskError as exc:
        parser.error(str(exc))
    return out


def held_out(task, n: int, seed: int) -> np.ndarray:
    from robot.point2d.held_out import held_out_starts

    return np.asarray(held_out_starts(task, n, seed))


def evaluator(task, starts: np.ndarray, kind: str):
    """``policy -> success rate`` from ``starts`` by the closed-form model of the simulated world
    (:meth:`~robot.point2d.planning_model.PointPlanningModel.of_simulator`: the planning model itself
    unless the task's ``[simulator]`` differs) or MuJoCo."""
    if kind == "model":
        from robot.point2d.planning_model import PointPlanningModel

        model = PointPlanningModel.of_simulator(task)
        return lambda policy: float(np.mean(model.simulate(policy, starts).success))
    from robot.point2d.rollout import success_rate

    return lambda policy: success_rate(task, policy, starts, mode="mean")


class OracleLearner:
    """The greedy oracle (uses the teacher): the best of ``n`` random candidates on validation starts."""

    def __init__(self, learner, validate, n_candidates: int):
        self.learner, self.validate, self.n = learner, validate, n_candidates

    def step(self) -> list:
        from models.errors import ActiveBGMMError

        lr = self.learner
        best, best_rate, tried = None, -1.0, []
        for x in lr.context(None).sample(self.n):
            try:
                demo = lr.world.demonstrate(x)
            except ActiveBGMMError:
                continue
            lr.demonstrations.append(demo)
            lr._fit()
            rate = self.validate(lr.poe)
            lr.demonstrations.pop()
            tried.append(rate)
            if rate > best_rate:
                best, best_rate = (x, demo), rate
        if best is not None:
            lr.demonstrations.append(best[1])
        lr._fit()
        return [] if best is None else [best[0].tolist()]


def iter_rounds(job: dict) -> Iterator[dict]:
    """One (layout, strategy, seed) learning curve: yields each round's row as it finishes."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from planner.loop import ActiveLearner
    from robot.registry import make_world

    task = load_layout(job["layout"], job.get("task"))
    split = job.get("split", "dev")
    if job.get("mismatch"):  # the simulated world differs from the task's nominal dynamics
        import dataclasses

        from robot.point2d.task import SimulatorConfig

        task = dataclasses.replace(task, simulator=SimulatorConfig(**job["mismatch"]))
    world = make_world(task, seed=job["seed"])
    if task.kind == "point2d":
        starts = held_out(world.task, job["held_out"], SPLITS[split])  # the world's units
        evaluate = evaluator(world.task, starts, job["evaluator"])
    else:  # the Panda: its own held-out starts (task file), MuJoCo rollouts
        if split != "dev":
            raise ValueError(f"--split {split}: the Panda's held-out starts are its task file's ([held_out]); "
                             f"the split applies to the 2D layouts")
        starts = np.asarray(world.held_out_starts())

        def evaluate(policy):
            return world.success_rate(policy, starts)
    name = job["strategy"]
    base_name, options = parse_spec(name)
    learner = ActiveLearner(world, strategy="random" if name == "oracle" else base_name, seed=job["seed"],
                            strategy_options=options,
                            evaluate=evaluate, monitor_q=job["monitor_q"], batch=job["batch"],
                            stabilizer=job.get("stabilizer"), n_components=job.get("n_components"),
                            planner_options={"n_jobs": job.get("planner_jobs", 1)})
    oracle = None
    if name == "oracle":
        val = held_out(world.task, job["held_out"] // 2, VALIDATION_SEED)
        oracle = OracleLearner(learner, evaluator(world.task, val, "model"), job["oracle_candidates"])
    base = {"layout": job["layout"], "strategy": name, "seed": job["seed"], "split": split,
            "evaluator": job["evaluator"],
            "stabilizer": job.get("stabilizer") or "default", "n_components": job.get("n_components"),
            **({"mismatch": job["mismatch"]} if job.get("mismatch") else {}),
            "held_out_sha": hashlib.sha256(starts.tobytes()).hexdigest()[:16],
            "initial_sha": hashlib.sha256(np.concatenate([d.states for d in learner.demonstrations]).tobytes()).hexdigest()[:16]}
    t0 = time.perf_counter()
    for it in range(job["rounds"] + 1):
        last = it == job["rounds"]
        if oracle is None:
            rec = learner.round(it, demonstrate=not last)
            row = base | {"round": it, "n_demos": rec.n_demos, "success": rec.success_rate,
                          "predicted_success": rec.predicted_success, "would_stop": rec.would_stop,
                          "q_entropy": rec.q_entropy, "queries": rec.queries,
                          "stabilizer_used": rec.stabilizer}
            if not last:
                learner._fit()
        else:
            n_demos = len(learner.demonstrations)
            rate = evaluate(learner.poe)
            row = base | {"round": it, "n_demos": n_demos, "success": rate,
                          "predicted_success": learner.predicted_success(), "would_stop": False,
                          "q_entropy": None, "queries": [] if last else oracle.step()}
        row["seconds"] = time.perf_counter() - t0
        yield row


def run_one(job: dict) -> list[dict]:
    """:func:`iter_rounds` as a list; each round is also appended to ``job['log']`` (if given) as it finishes."""
    rows = []
    for row in iter_rounds(job):
        rows.append(row)
        if job.get("log"):
            with open(job["log"], "a") as fh:
                fh.write(json.dumps(row) + "\n")
    return rows


def sweep(backend: SweepBackend, jobs: list[dict], log: Path, rounds: int) -> tuple[list[dict], list[dict]]:
    """Every job's :func:`iter_rounds` on ``backend``; each row is appended to ``log`` as the driver receives it.

    One progress bar counts the finished rounds of the whole sweep (its ETA is the
    sweep's). A run that fails is reported (layout, strategy, seed, error) and the
    others go on; its rows so far stay in ``log`` (``--resume`` runs it again).

    Returns:
        ``(rows, failures)``: the rows of the runs that finished, in job order (the
        same whatever the backend and the order the runs finished), and one dict per
        failed run (``layout``, ``strategy``, ``seed``, ``error``, ``traceback``).
    """
    from tqdm import tqdm

    per_run = rounds + 1
    got: dict[int, list[dict]] = {i: [] for i in range(len(jobs))}
    finished: set[int] = set()
    failures: list[dict] = []
    with open(log, "a") as fh, tqdm(total=len(jobs) * per_run, desc="rounds", unit="round", smoothing=0.1,
                                    file=sys.stderr) as bar:
        for event in backend.run(iter_rounds, jobs):
            if isinstance(event, RoundFinished):
                fh.write(json.dumps(event.row) + "\n")
                fh.flush()
                got[event.index].append(event.row)
                bar.update(1)
            elif isinstance(event, RunFailed):
                job = jobs[event.index]
                failures.append({"layout": job["layout"], "strategy": job["strategy"], "seed": job["seed"],
                                 "error": event.error, "traceback": event.traceback})
                bar.total -= per_run - len(got[event.index])  # the rounds it will not run
                bar.write(f"run failed: {job['layout']} / {job['strategy']} / seed {job['seed']}: {event.error}",
                          file=sys.stderr)
            else:
                finished.add(event.index)
            bar.set_postfix_str(f"runs {len(finished)}/{len(jobs)}" + (f", {len(failures)} failed" if failures else ""))
    return [row for i in sorted(finished) for row in got[i]], failures


def _run_key(row: dict) -> tuple:
    """What makes two runs the same: layout, strategy, seed and the settings that change the rows."""
    stabilizer = row.get("stabilizer", "auto")  # rows before the kind's default were "auto"
    return (row["layout"], row["strategy"], row["seed"], row.get("split", "dev"), row.get("evaluator"),
            stabilizer or "default", row.get("n_components"), json.dumps(row.get("mismatch") or None, sort_keys=True))


def completed_runs(log: Path, rounds: int) -> dict[tuple, list[dict]]:
    """The runs of ``log`` (a ``.jsonl``) with every round ``0..rounds``, by :func:`_run_key`."""
    by: dict[tuple, dict[int, dict]] = {}
    for line in log.read_text().splitlines():
        if line.strip():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
            by.setdefault(_run_key(row), {})[row["round"]] = row
    return {k: [v[i] for i in range(rounds + 1)] for k, v in by.items() if set(v) >= set(range(rounds + 1))}


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"coverage@radius=0.2,n_candidates=100"`` -> ``("coverage", {"radius": 0.2, "n_candidates": 100})``."""
    name, _, rest = spec.partition("@")
    options = {}
    for item in filter(None, rest.split(";")):
        key, _, value = item.partition("=")
        options[key] = json.loads(value)
    return name, options


def first_reaching(curve: np.ndarray, demos: np.ndarray, level: float) -> float:
    hit = np.flatnonzero(curve >= level)
    return float(demos[hit[0]]) if len(hit) else np.inf


def summarise(rows: list[dict], file=None) -> dict:
    """Per layout and strategy: mean ± SE per round, demos to 80/90 % (median), paired difference to random.

    Rows of both splits are summarised apart, as ``"<layout> [dev]"`` and ``"<layout> [test]"``.
    """
    file = file or sys.stdout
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


def splits_of(rows: list[dict]) -> list[str]:
    """The splits of ``rows`` (a row without one is ``dev``)."""
    return sorted({r.get("split", "dev") for r in rows})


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--layouts", default=",".join(LAYOUTS),
                   help="comma-separated task names or files; genN or gen:A-B for generated random layouts")
    p.add_argument("--split", choices=tuple(SPLITS), default="dev",
                   help="the held-out starts: dev (seed HELD_OUT_SEED, for choosing) or test (TEST_SEED, for reporting)")
    p.add_argument("--strategies", default=",".join(STRATEGIES),
                   help="comma-separated; a strategy's options after '@', separated by ';' (coverage@radius=0.2)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0,
                   help="run seeds first-seed .. first-seed + seeds - 1 (split one benchmark over processes or machines)")
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--held-out", type=int, default=100)
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--evaluator", choices=("model", "mujoco"), default="model")
    p.add_argument("--n-components", type=int, default=None, help="BGMM components (default: the task kind's)")
    p.add_argument("--stabilizer", default=None, metavar="NAME",
                   help="the tracker's covariance in the executed product of experts (planner.loop.STABILIZERS; "
                        "default: the task kind's, rows say 'default')")
    p.add_argument("--mismatch", default=None, metavar="KEY=VALUE,...",
                   help="a 2D simulated world that differs from the task's nominal dynamics, as [simulator] keys "
                        "(servo_rate=20,actuator_gain=0.7,actuation_noise=0.1): strategies plan with the nominal "
                        "planning model, the teacher and the evaluator live in the mismatched world")
    p.add_argument("--oracle-candidates", type=int, default=10)
    p.add_argument("--monitor-q", action="store_true", help="fit q every round for every strategy (H2(q) in the rows)")
    p.add_argument("--jobs", type=int, default=None,
                   help="runs at once: local processes (default 2), or the CPUs of the local Ray started by "
                        "--backend ray (default: the machine's; not used with --address)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: forked processes of this machine; ray: each run a Ray task (bench/sweep_backends.py)")
    p.add_argument("--address", default=None,
                   help="--backend ray: the cluster to run on ('auto': the one this machine joined with "
                        "'ray start'); default: a local Ray started here")
    p.add_argument("--worker-root", type=Path, default=None,
                   help="--backend ray: this repository's folder on the cluster's machines (default: the same as here)")
    p.add_argument("--planner-jobs", type=int, default=1,
                   help="processes of each run's own planner (planner.parallel); a Ray task declares this many CPUs "
                        "(local: --jobs x --planner-jobs processes in all)")
    p.add_argument("--out", type=Path, default=Path("bench/results/learning_curves"))
    p.add_argument("--figure", type=Path, default=None, help="default: <out>.png")
    p.add_argument("--resume", action="store_true",
                   help="keep the complete runs already in <out>.jsonl (same layout, strategy, seed and settings) "
                        "and run only the others")
    p.add_argument("--from", dest="sources", type=Path, nargs="+", default=None,
                   help="summarise the rows of earlier runs (their .json or .jsonl files) instead of running")
    args = p.parse_args(argv)
    if args.sources:
        rows = []
        for src in args.sources:
            if not src.is_file():
                p.error(f"--from: no such file {src}")
            text = src.read_text()
            rows += ([json.loads(line) for line in text.splitlines() if line.strip()] if src.suffix == ".jsonl"
                     else json.loads(text)["rows"])
        summary = summarise(rows)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"sources": [str(s) for s in args.sources], "split": splits_of(rows),
                                   "summary": summary, "rows": rows}, indent=1))
        os.replace(tmp, args.out.with_suffix(".json"))
        print("figure:", figure(summary, args.figure or args.out.with_suffix(".png")))
        return 0
    from planner.strategies import STRATEGIES as KNOWN

    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    for s in strategies:
        if parse_spec(s)[0] not in KNOWN and s != "oracle":
            p.error(f"unknown strategy {s!r}; known: {', '.join(sorted(KNOWN))}, oracle")
    if (args.seeds < 1 or args.first_seed < 0 or args.rounds < 0 or args.held_out < 2
            or (args.jobs is not None and args.jobs < 1) or args.planner_jobs < 1):
        p.error("--seeds, --jobs, --planner-jobs >= 1, --first-seed, --rounds >= 0, --held-out >= 2")
    from models.errors import ActiveBGMMError

    root = args.worker_root or ROOT
    try:
        backend = make_backend(args.backend, jobs=args.jobs, address=args.address, cpus_per_run=args.planner_jobs,
                               python_path=(str(root), str(root / "bench")), env=WORKER_ENV)
    except ActiveBGMMError as exc:
        p.error(str(exc))
    mismatch = parse_mismatch(p, args.mismatch)
    try:
        layouts = expand_layouts(args.layouts)
    except ActiveBGMMError as exc:
        p.error(f"--layouts: {exc}")
    # a generated layout is drawn once here and sent to the runs as its table
    tables = {l: load_layout(l).to_dict() for l in layouts if generated_seed(l) is not None}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    log = args.out.with_suffix(".jsonl")
    jobs = [dict(layout=l, strategy=s, seed=sd, rounds=args.rounds, held_out=args.held_out, batch=args.batch,
                 evaluator=args.evaluator, stabilizer=args.stabilizer, oracle_candidates=args.oracle_candidates,
                 monitor_q=args.monitor_q, n_components=args.n_components, planner_jobs=args.planner_jobs,
                 mismatch=mismatch, split=args.split, **({"task": tables[l]} if l in tables else {}))
            for l in layouts for sd in range(args.first_seed, args.first_seed + args.seeds)
            for s in strategies]
    rows: list[dict] = []
    if args.resume and log.is_file():
        done = completed_runs(log, args.rounds)
        keep = [j for j in jobs if _run_key(j) in done]
        for j in keep:
            rows += done[_run_key(j)]
        jobs = [j for j in jobs if _run_key(j) not in done]
        print(f"--resume: {len(keep)} complete runs kept from {log}, {len(jobs)} to run", file=sys.stderr)
    tmp_log = log.with_suffix(".jsonl.tmp")
    tmp_log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    os.replace(tmp_log, log)
    with backend:
        t0 = time.perf_counter()
        new_rows, failures = sweep(backend, jobs, log, args.rounds)
        seconds = time.perf_counter() - t0
    rows += new_rows
    print(f"\n{len(jobs)} runs in {seconds:.0f} s ({backend.describe()}, evaluator {args.evaluator})"
          + (f"; {len(failures)} failed" if failures else ""))
    for f in failures:
        print(f"  failed: {f['layout']} / {f['strategy']} / seed {f['seed']}: {f['error']}")
    summary = summarise(rows) if rows else {}
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "split": args.split,
                               "seconds": seconds,
                               "backend": {"name": backend.name, "where": backend.describe(),
                                           "start_seconds": backend.start_seconds},
                               "summary": summary, "rows": rows, "failures": failures}, indent=1))
    os.replace(tmp, args.out.with_suffix(".json"))
    if summary:
        print("figure:", figure(summary, args.figure or args.out.with_suffix(".png")))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

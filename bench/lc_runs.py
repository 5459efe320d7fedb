"""One run of the learning-curve benchmark: its layouts (built-in, generated ``gen:A-B``, ``--mismatch``),
held-out starts and evaluator, and the rounds of one (layout, strategy, seed) run (:func:`run_one`, what
every backend executes); ``bench/learning_curves.py`` is the command."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
import time
from typing import Iterator

import numpy as np

LAYOUTS = ("reach2d", "reach2d_corridor", "reach2d_maze")


STRATEGIES = ("visits", "paper", "random", "oracle")


HELD_OUT_SEED, VALIDATION_SEED, TEST_SEED = 1000, 2000, 3000


#: ``--split`` -> the held-out starts' seed (dev: where defaults are chosen; test: where they are reported).
SPLITS = {"dev": HELD_OUT_SEED, "test": TEST_SEED}


#: The value of a row field that rows written before the field lack (split: dev; one fit; no warm candidate).
ROW_DEFAULTS = {"split": "dev", "fit_seeds": 1, "fit_warm": False}


def row_value(row: dict, field: str):
    """``row[field]``, or :data:`ROW_DEFAULTS`' value for a row written before the field (else ``None``)."""
    return row.get(field, ROW_DEFAULTS.get(field))


def read_rows(path: Path) -> list[dict]:
    """The rows of a learning-curve file: its ``.jsonl`` log (one row per line) or its ``.json`` summary."""
    text = Path(path).read_text()
    if Path(path).suffix == ".jsonl":
        return [json.loads(line) for line in text.splitlines() if line.strip()]
    return json.loads(text)["rows"]


def panda_test_seed(dev_seed: int) -> int:
    """The Panda's ``test`` held-out seed: derived from the task file's own (``dev``) one and
    :data:`TEST_SEED` by ``numpy.random.SeedSequence``, so the test starts are other draws of the
    task's held-out rule (same count, same region, same teacher check) and differ from the dev ones."""
    return int(np.random.SeedSequence([int(dev_seed), TEST_SEED]).generate_state(1)[0])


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


def refit_settings(task, fit_seeds: int | None, fit_warm: bool | None) -> dict:
    """A run's ``fit_seeds`` and ``fit_warm``: the given ones, else the task kind's (what the learner uses and
    its rows record, so that ``--resume`` finds a run whether its settings were given or the defaults)."""
    from planner.defaults import FIT_SEEDS, FIT_WARM
    from robot.registry import task_defaults

    kind = task_defaults(task)
    return {"fit_seeds": kind.get("fit_seeds", FIT_SEEDS) if fit_seeds is None else fit_seeds,
            "fit_warm": bool(kind.get("fit_warm", FIT_WARM) if fit_warm is None else fit_warm)}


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


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"coverage@radius=0.2,n_candidates=100"`` -> ``("coverage", {"radius": 0.2, "n_candidates": 100})``."""
    name, _, rest = spec.partition("@")
    options = {}
    for item in filter(None, rest.split(";")):
        key, _, value = item.partition("=")
        options[key] = json.loads(value)
    return name, options


def iter_rounds(job: dict) -> Iterator[dict]:
    """One (layout, strategy, seed) learning curve: yields each round's row as it finishes."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from planner.loop import ActiveLearner
    from robot.registry import make_world

    task = load_layout(job["layout"], job.get("task"))
    split = job.get("split", "dev")
    if job.get("mismatch"):  # the simulated world differs from the task's nominal dynamics
        from robot.point2d.task import SimulatorConfig

        task = dataclasses.replace(task, simulator=SimulatorConfig(**job["mismatch"]))
    if task.kind != "point2d" and split != "dev":  # the Panda: other draws of its own held-out rule
        task = dataclasses.replace(task, held_out_seed=panda_test_seed(task.held_out_seed))
    world = make_world(task, seed=job["seed"])
    if task.kind == "point2d":
        starts = held_out(world.task, job["held_out"], SPLITS[split])  # the world's units
        evaluate = evaluator(world.task, starts, job["evaluator"])
    else:  # the Panda: its own held-out starts (task file, or their test draws), MuJoCo rollouts
        starts = np.asarray(world.held_out_starts())

        def evaluate(policy):
            return world.success_rate(policy, starts)
    name = job["strategy"]
    base_name, options = parse_spec(name)
    learner = ActiveLearner(world, strategy="random" if name == "oracle" else base_name, seed=job["seed"],
                            strategy_options=options,
                            evaluate=evaluate, monitor_q=job["monitor_q"], batch=job["batch"],
                            stabilizer=job.get("stabilizer"), n_components=job.get("n_components"),
                            fit_seeds=job.get("fit_seeds"), fit_warm=job.get("fit_warm"),
                            planner_options={"n_jobs": job.get("planner_jobs", 1)})
    oracle = None
    if name == "oracle":
        val = held_out(world.task, job["held_out"] // 2, VALIDATION_SEED)
        oracle = OracleLearner(learner, evaluator(world.task, val, "model"), job["oracle_candidates"])
    base = {"layout": job["layout"], "strategy": name, "seed": job["seed"], "split": split,
            "evaluator": job["evaluator"],
            "stabilizer": job.get("stabilizer") or "default", "n_components": job.get("n_components"),
            **({"mismatch": job["mismatch"]} if job.get("mismatch") else {}),
            "fit_seeds": learner.fit_seeds,  # the effective one (rows before the field: 1)
            **({"fit_warm": True} if learner.fit_warm else {}),  # the effective one (rows without it: no warm)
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

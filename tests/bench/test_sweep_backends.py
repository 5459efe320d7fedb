"""The sweep backends of the learning-curve benchmark: Ray gives the process backend's rows, failures stay local.

The rows are compared row for row (timings aside) between ``--backend local`` and
``--backend ray`` on a reduced 2D sweep; the failure, progress and missing-extra
tests use a stand-in for a run (:func:`_fake_rounds`) so they take no planner time.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import learning_curves as lc  # noqa: E402
import sweep_backends as sb  # noqa: E402

from models.errors import InvalidInputError, MissingDependencyError  # noqa: E402

FULL = os.environ.get("ACTIVE_BGMM_FULL") == "1"

#: The run :func:`_fake_rounds` fails after its first round.
FAILING = ("reach2d_corridor", "random", 1)


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def _jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _fake_rounds(job: dict):
    """A stand-in for :func:`learning_curves.iter_rounds`: plain rows, and an error in the run :data:`FAILING`."""
    for it in range(job["rounds"] + 1):
        if (job["layout"], job["strategy"], job["seed"]) == FAILING and it == 1:
            raise RuntimeError("injected failure")
        yield {"layout": job["layout"], "strategy": job["strategy"], "seed": job["seed"], "evaluator": job["evaluator"],
               "stabilizer": "default", "n_components": None, "round": it, "n_demos": 2 + it,
               "success": 0.1 * it + 0.01 * job["seed"], "predicted_success": None, "q_entropy": None, "seconds": 0.0}


def _sweep_flags(out: Path, seeds: int, rounds: int) -> list[str]:
    return ["--layouts", "reach2d,reach2d_corridor", "--strategies", "random,visits@n_candidates=30",
            "--seeds", str(seeds), "--rounds", str(rounds), "--held-out", "10", "--out", str(out)]


@pytest.mark.slow
def test_ray_backend_gives_the_process_backends_rows(tmp_path):
    """2 layouts x 2 strategies on both backends: the same rows, in the same order.

    The default (CI) form runs 1 seed x 1 round (rounds 0 and 1: one query and
    demonstration); ACTIVE_BGMM_FULL=1 runs 2 seeds x 2 rounds.
    """
    pytest.importorskip("ray")
    seeds, rounds = (2, 2) if FULL else (1, 1)
    local, ray = tmp_path / "local", tmp_path / "ray"
    assert lc.main(_sweep_flags(local, seeds, rounds) + ["--backend", "local", "--jobs", "2"]) == 0
    assert lc.main(_sweep_flags(ray, seeds, rounds) + ["--backend", "ray", "--jobs", "2"]) == 0
    a, b = (json.loads(p.with_suffix(".json").read_text()) for p in (local, ray))
    assert len(a["rows"]) == 2 * 2 * seeds * (rounds + 1)
    assert _strip(a["rows"]) == _strip(b["rows"])  # the summary's rows: job order on both
    key = lambda r: (r["layout"], r["strategy"], r["seed"], r["round"])  # noqa: E731
    # the logs were appended as rounds finished (in either order): the same rows
    assert sorted(_strip(_jsonl(local.with_suffix(".jsonl"))), key=key) == \
        sorted(_strip(_jsonl(ray.with_suffix(".jsonl"))), key=key) == sorted(_strip(a["rows"]), key=key)
    assert a["summary"] == b["summary"] and a["failures"] == b["failures"] == []


@pytest.mark.parametrize("backend", ["local-1", "local-2", "ray"])
def test_a_failed_run_is_reported_and_the_others_go_on(tmp_path, monkeypatch, capsys, backend):
    if backend == "ray":
        pytest.importorskip("ray")
        # the Ray workers import this module to find _fake_rounds
        monkeypatch.setattr(sb.RayBackend, "runtime_env", lambda self: {"env_vars": {"PYTHONPATH": os.pathsep.join(
            [str(ROOT), str(ROOT / "bench"), str(ROOT / "tests" / "bench")])}})
        flags = ["--backend", "ray", "--jobs", "2"]
    else:
        flags = ["--backend", "local", "--jobs", backend[-1]]
    monkeypatch.setattr(lc, "iter_rounds", _fake_rounds)
    out = tmp_path / "lc"
    base = ["--layouts", "reach2d,reach2d_corridor", "--strategies", "random,visits", "--seeds", "2",
            "--rounds", "2", "--out", str(out), *flags]
    assert lc.main(base) == 1
    err = capsys.readouterr().err
    assert "run failed: reach2d_corridor / random / seed 1: RuntimeError: injected failure" in err
    assert "22/22" in err  # one bar over the sweep: 8 runs x 3 rounds, less the 2 the failed run will not do
    data = json.loads(out.with_suffix(".json").read_text())
    assert len(data["rows"]) == 7 * 3 and not any(
        (r["layout"], r["strategy"], r["seed"]) == FAILING for r in data["rows"])
    (failure,) = data["failures"]
    assert (failure["layout"], failure["strategy"], failure["seed"]) == FAILING
    assert failure["error"] == "RuntimeError: injected failure" and "_fake_rounds" in failure["traceback"]
    logged = _jsonl(out.with_suffix(".jsonl"))
    assert len(logged) == 7 * 3 + 1  # the failed run's first round is in the log too
    # --resume (on the local backend, whichever wrote the log) keeps the 7 complete runs and runs the
    # failed one again (it fails again: the same report)
    assert lc.main(base[: base.index("--backend")] + ["--backend", "local", "--jobs", "1", "--resume"]) == 1
    err = capsys.readouterr().err
    assert "--resume: 7 complete runs kept" in err and "1/1" in err and "injected failure" in err
    assert len(json.loads(out.with_suffix(".json").read_text())["rows"]) == 7 * 3


def test_the_process_backend_streams_every_event_once():
    events = list(sb.ProcessBackend(2).run(_fake_rounds, [
        dict(layout=FAILING[0], strategy=FAILING[1], seed=FAILING[2], rounds=2, evaluator="model"),
        dict(layout="reach2d", strategy="random", seed=0, rounds=2, evaluator="model")]))
    ends = [e for e in events if not isinstance(e, sb.RoundFinished)]
    assert sorted((type(e).__name__, e.index) for e in ends) == [("RunFailed", 0), ("RunFinished", 1)]
    assert [e.row["round"] for e in events if isinstance(e, sb.RoundFinished) and e.index == 1] == [0, 1, 2]
    assert [e.row["round"] for e in events if isinstance(e, sb.RoundFinished) and e.index == 0] == [0]


def test_a_missing_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(MissingDependencyError, match=r'pip install -e "\.\[cluster\]"'):
        sb.import_ray()
    assert issubclass(MissingDependencyError, ImportError)
    out = tmp_path / "lc"
    with pytest.raises(SystemExit) as exc:
        lc.main(["--layouts", "reach2d", "--strategies", "random", "--rounds", "0", "--backend", "ray",
                 "--out", str(out)])
    assert exc.value.code == 2
    assert 'the ray backend needs Ray' in capsys.readouterr().err
    assert not out.with_suffix(".jsonl").exists()


def test_backend_settings_are_checked():
    with pytest.raises(InvalidInputError, match="unknown backend 'dask'"):
        sb.make_backend("dask")
    with pytest.raises(InvalidInputError, match="--address is for the ray backend"):
        sb.make_backend("local", address="auto")
    with pytest.raises(InvalidInputError, match="n_jobs must be an integer >= 1, got 0"):
        sb.ProcessBackend(0)
    with pytest.raises(InvalidInputError, match="cpus_per_run must be an integer >= 1, got 0"):
        sb.RayBackend(cpus_per_run=0)
    env = sb.RayBackend(python_path=["/a", "/b"], env={"OMP_NUM_THREADS": "1"}).runtime_env()["env_vars"]
    assert env["PYTHONPATH"].split(os.pathsep)[:2] == ["/a", "/b"] and env["OMP_NUM_THREADS"] == "1"


def _dying_rounds(job: dict):
    yield {"round": 0}
    if job["seed"] == 1:
        os._exit(3)  # a worker killed mid-run (no exception to report)
    yield {"round": 1}


def test_a_dead_worker_process_is_reported_not_waited_for():
    jobs = [dict(seed=s) for s in range(3)]
    events = list(sb.ProcessBackend(2).run(_dying_rounds, jobs))
    ends = {e.index: e for e in events if not isinstance(e, sb.RoundFinished)}
    assert sorted(ends) == [0, 1, 2]  # every run ends exactly once, the sweep does not hang
    assert isinstance(ends[1], sb.RunFailed) and ends[1].error.startswith("worker process died: BrokenProcessPool")

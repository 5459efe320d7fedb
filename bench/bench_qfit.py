"""Timing of :class:`planner.qfit.ReverseKLFit` on the real information-density target.

The target is the one the planner builds (``planner.target.Target``):
``H2(p_ep(u | x)) + β log p_sim(x)`` of a :class:`models.BGMMPolicy` fitted
to synthetic smooth state-action data (Dx = Du = D), with the policy's
numbers as the NLP parameters. Per case, in the same run:

* 2-D (K = 6 q components, 8 policy components): IPOPT with the exact
  chain-rule Hessian (the default up to 4-D) against L-BFGS-B;
* 7-D (K = 10, 20 policy components, the Panda's sizes): L-BFGS-B on the
  vectorised batch (``batch_log_target``, serial and on 2 threads) against
  L-BFGS-B on the point function mapped over the draws and expanded to SX
  (the baseline: what the fit did without the batch).

Each case: construction time, a cold fit (from the box), then warm fits
after small parameter perturbations (as across active-learning rounds).
Wall seconds, medians; the machine is shared, compare the ratios.

Run: ``python bench/bench_qfit.py``
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models import BGMMPolicy  # noqa: E402
from planner.qfit import ReverseKLFit  # noqa: E402
from planner.target import Target  # noqa: E402
from planner.terms import InformationDensity, RegionPrior  # noqa: E402

__all__ = ["main"]


def make_target(dim: int, n_policy: int, seed: int = 0) -> tuple[Target, tuple[np.ndarray, np.ndarray]]:
    """The planner's target for a BGMM fitted to strands of a smooth vector field on ``[-1, 1]^dim``."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, (40 * n_policy, 1))
    direction = rng.normal(size=(1, dim))
    X = np.tanh(2 * (t - 0.5) * direction + 0.3 * np.sin(5 * t + np.arange(dim))) + 0.02 * rng.normal(size=(t.size, dim))
    U = np.cos(3 * X[:, ::-1]) + 0.05 * rng.normal(size=X.shape)
    policy = BGMMPolicy(n_policy, random_state=seed).fit(X, U)
    low, high = -np.ones(dim), np.ones(dim)
    return Target([InformationDensity(policy), RegionPrior(low, high)], dim), (low, high)


def run_case(name: str, target: Target, box, k: int, n_draws: int, repeats: int, **fit_options) -> dict:
    t0 = time.perf_counter()
    fitter = ReverseKLFit(target.function, target.dim, n_components=k, n_draws=n_draws, seed=0,
                          n_params=target.n_params, bounds=box, **fit_options)
    build = time.perf_counter() - t0
    p = target.parameters()
    rng = np.random.default_rng(1)
    cold = fitter.fit(p)
    warm, prev, p_cur = [], cold, p
    for _ in range(repeats):
        p_cur = p_cur + rng.normal(0.0, 1e-3, p_cur.shape) * (np.abs(p_cur) > 0)
        prev = fitter.fit(p_cur, init=prev.q)
        warm.append(prev)
    return {"name": name, "build": build, "cold": cold, "warm": float(np.median([w.seconds for w in warm])),
            "warm_iters": int(np.median([w.iterations for w in warm]))}


def report(rows: list[dict]) -> None:
    base = rows[-1]["cold"].seconds
    print(f"{'case':<58} {'build s':>8} {'cold s':>8} {'iters':>6} {'KL':>9} {'warm s':>7} {'vs last':>8}")
    for r in rows:
        c = r["cold"]
        print(f"{r['name']:<58} {r['build']:>8.2f} {c.seconds:>8.3f} {c.iterations:>6} {c.kl:>9.3f} "
              f"{r['warm']:>7.3f} {c.seconds / base:>8.2f}")
    print()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="warm fits per case (default 3)")
    ap.add_argument("--max-iter", type=int, default=30, help="L-BFGS-B iterations per phase in 7-D (default 30)")
    args = ap.parse_args(argv)

    target, box = make_target(2, 8)
    print(f"2-D: target {target.function.n_instructions()} SX instructions, K = 6 x 8 draws")
    report([
        run_case("IPOPT, exact chain-rule Hessian, batch objective (ours)", target, box, 6, 8, args.repeats,
                 hessian="exact", batch_log_target=target.batch_function(48)),
        run_case("L-BFGS-B, batch objective", target, box, 6, 8, args.repeats,
                 hessian="limited-memory", max_iter=200, batch_log_target=target.batch_function(48)),
    ])

    target, box = make_target(7, 20)
    n = 10 * 8
    print(f"7-D: target {target.function.n_instructions()} SX instructions, K = 10 x 8 draws, "
          f"max_iter {args.max_iter} per phase")
    report([
        run_case("L-BFGS-B, batch objective on 2 threads (ours)", target, box, 10, 8, args.repeats,
                 hessian="limited-memory", max_iter=args.max_iter, batch_log_target=target.batch_function(n, threads=2)),
        run_case("L-BFGS-B, batch objective, 1 thread", target, box, 10, 8, args.repeats,
                 hessian="limited-memory", max_iter=args.max_iter, batch_log_target=target.batch_function(n)),
        run_case("L-BFGS-B, point function mapped and expanded (baseline)", target, box, 10, 8, args.repeats,
                 hessian="limited-memory", max_iter=args.max_iter),
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())

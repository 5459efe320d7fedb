"""Timing of :class:`planner.qfit.ReverseKLFit` on the real information-density target.

The target is the one the planner builds (``planner.target.Target``):
``H2(p_ep(u | x)) + β log p_sim(x)`` of a :class:`models.BGMMPolicy` fitted
to synthetic smooth state-action data (Dx = Du = D), with the policy's
numbers as the NLP parameters. Per case, in the same run:

* 2-D (K = 6 q components, 8 policy components): IPOPT with the exact
  chain-rule Hessian (the default up to 4-D) on the target's numpy values, gradients
  and Hessians (what the planner passes), against the same on CasADi's derivatives
  of the point function, and against L-BFGS-B;
* 7-D (K = 10, 20 policy components, the Panda's sizes): L-BFGS-B on the
  closed-form objective with the target's numpy values and gradients
  (``target_value_and_gradient``, what the planner passes) against the same
  closed form on the point function mapped over the draws with CasADi's gradient.

Each case: construction time, a cold fit (from the box), then warm fits
after small parameter perturbations (as across active-learning rounds).
Wall seconds, medians; the machine is shared, compare the ratios.

Then, per case, the baseline a user of this family of methods knows:
reparameterised variational inference of the same mixture (the same
parameters ``w``, the same box and std bounds by projection) with Adam at
learning rate 0.005 (as tf_robot_learning's ``VariationalGMM``), fresh
standard-normal draws every step (the same number per component), all weights
free, from the same initial mixture, until its KL on our fixed draws reaches
our cold fit's (checked every 25 steps, the check not timed) or a time cap.
Both KLs are reported twice: on the fixed draws (the objective ours minimises)
and as an independent Monte Carlo estimate ``E_q[log q - log p̃]`` on 4,000
fresh draws from each fitted q.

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
from planner.qfit.mixture_kl import MixtureKL  # noqa: E402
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


def fresh_kl(q, target: Target, p: np.ndarray, n: int = 4000, seed: int = 5) -> float:
    """``E_q[log q - log p̃]`` on ``n`` fresh draws from ``q`` (independent of the fixed draws)."""
    x = q.sample(n, np.random.default_rng(seed))
    return float(np.mean(q.logpdf(x) - target.evaluate(x, p)))


def vi_adam(target: Target, box, k: int, n_draws: int, goal: float, max_seconds: float, lr: float = 0.005,
            check_every: int = 25, seed: int = 0) -> dict:
    """Reparameterised VI of the same mixture with Adam (fresh draws each step) until the fixed-draw KL <= goal."""
    fitter = ReverseKLFit(target.function, target.dim, n_components=k, n_draws=n_draws, seed=0, n_params=target.n_params,
                          bounds=box, hessian="limited-memory", target_value_and_gradient=target.value_and_gradient)
    layout, p = fitter._layout, target.parameters()
    w = fitter._clip(layout.pack(fitter.init_from_bounds(*box, np.random.default_rng(0))))
    rng = np.random.default_rng(seed)
    m1, m2 = np.zeros_like(w), np.zeros_like(w)
    b1, b2, tiny = 0.9, 0.999, 1e-8
    seconds, step, kl = 0.0, 0, fitter.kl_estimate(layout.mixture(w), p)
    while kl > goal and seconds < max_seconds:
        t0 = time.perf_counter()
        for _ in range(check_every):
            step += 1
            mk = MixtureKL(layout, rng.standard_normal((k, target.dim, n_draws)))
            f, g = target.value_and_gradient(mk.points(w), p)
            _, grad = mk.value_and_gradient(w, f, g)
            m1 = b1 * m1 + (1 - b1) * grad
            m2 = b2 * m2 + (1 - b2) * grad**2
            w = fitter._clip(w - lr * (m1 / (1 - b1**step)) / (np.sqrt(m2 / (1 - b2**step)) + tiny))
        seconds += time.perf_counter() - t0
        kl = fitter.kl_estimate(layout.mixture(w), p)  # not timed
    return {"seconds": seconds, "steps": step, "kl": kl, "q": layout.mixture(w), "reached": kl <= goal}


def vi_report(name: str, ours: dict, target: Target, box, k: int, n_draws: int, max_seconds: float) -> None:
    c = ours["cold"]
    p = target.parameters()
    vi = vi_adam(target, box, k, n_draws, c.kl, max_seconds)
    print(f"{name}: VI baseline (Adam lr 0.005, fresh draws) to our cold fit's KL")
    print(f"  {'method':<44} {'seconds':>8} {'KL fixed draws':>15} {'KL fresh 4000':>14}")
    print(f"  {'ours (cold fit)':<44} {c.seconds:>8.3f} {c.kl:>15.4f} {fresh_kl(c.q, target, p):>14.4f}")
    label = f"VI Adam, {vi['steps']} steps" + ("" if vi["reached"] else f" (cap {max_seconds:g} s, not reached)")
    print(f"  {label:<44} {vi['seconds']:>8.3f} {vi['kl']:>15.4f} {fresh_kl(vi['q'], target, p):>14.4f}")
    ratio = vi["seconds"] / c.seconds
    # VI stops at the first check where its KL is at most ours: then both reached the same KL
    # and the ratio is the time to it; otherwise VI ran to the cap and ours must be lower.
    same_or_lower = vi["reached"] or c.kl <= vi["kl"]
    print(f"  ours is {ratio:.1f}x faster" + (" to the same KL" if vi["reached"] else " (at least)") + " at "
          + ("equal or lower" if same_or_lower else "HIGHER") + " KL on the fixed draws; target >= 10x: "
          + ("MET" if ratio >= 10 and same_or_lower else "NOT MET"))
    print()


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
    ap.add_argument("--vi-seconds", type=float, default=120.0, help="time cap of the VI baseline per case (default 120)")
    args = ap.parse_args(argv)

    target, box = make_target(2, 8)
    print(f"2-D: target {target.function.n_instructions()} SX instructions, K = 6 x 8 draws")
    rows = [
        run_case("IPOPT, exact chain-rule Hessian, numpy target (ours)", target, box, 6, 8, args.repeats,
                 hessian="exact", target_value_and_gradient=target.value_and_gradient,
                 target_value_gradient_hessian=target.value_gradient_hessian),
        run_case("IPOPT, exact chain-rule Hessian, CasADi derivatives of the point fn", target, box, 6, 8,
                 args.repeats, hessian="exact"),
        run_case("L-BFGS-B, closed form + numpy target", target, box, 6, 8, args.repeats,
                 hessian="limited-memory", max_iter=200, target_value_and_gradient=target.value_and_gradient),
    ]
    report(rows)
    vi_report("2-D", rows[0], target, box, 6, 8, args.vi_seconds)

    target, box = make_target(7, 20)
    print(f"7-D: target {target.function.n_instructions()} SX instructions, K = 10 x 8 draws, "
          f"max_iter {args.max_iter} per phase")
    rows = [
        run_case("L-BFGS-B, closed form + numpy target (ours)", target, box, 10, 8, args.repeats,
                 hessian="limited-memory", max_iter=args.max_iter, target_value_and_gradient=target.value_and_gradient),
        run_case("L-BFGS-B, closed form + CasADi gradient of the mapped point fn", target, box, 10, 8, args.repeats,
                 hessian="limited-memory", max_iter=args.max_iter),
    ]
    report(rows)
    vi_report("7-D", rows[0], target, box, 10, 8, args.vi_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Per-state cost of the policy's uncertainty, Panda-sized: ``condition`` + epistemic moment match + ``renyi2``.

Model: a :class:`models.BGMMPolicy` with ``n_components=20`` fitted on synthetic
14-D data (``Dx = Du = 7``): 20 well-separated state clusters of 150 points,
actions ``tanh(W x)`` plus noise; all 20 components survive the pruning.

Timed, per state (median over ``--repeats`` runs):

* fast path, one state at a time and a batch of 1,000 states::

      renyi2(policy.condition(x).moment_matched("epistemic"))

  (structured covariances ``s_k(x) S_s,k`` and precomputed pair eigenbases, math.md §5b);
* baseline, the straightforward per-state approach: ``gmr.GMM.condition`` of the
  moment-matched joint Gaussian mixture on the 7 state dimensions, then H2 with a
  plain loop over the K(K+1)/2 pairs, one Cholesky of ``Σ_i + Σ_j`` per pair.

Checks (max abs difference, printed):

* the fast H2 of the epistemic conditional against the plain pair loop on the same mixtures;
* the conditional means against gmr's (the regression is the same for t and Gaussian);
* the whole pipeline in the Gaussian limit (dofs 1e7, scales = the moment-matched joint
  covariances): fast ``renyi2(condition(x).moment_matched("total"))`` against the baseline,
  at states near the data (the t conditional differs from GMR by O(δ²/ν)).

Times are wall clock and CPU (process) time; on a shared machine the CPU column is the
steadier one.

Run: ``python bench/bench_policy.py [--repeats 20] [--batch 1000] [--baseline-states 50]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from threadpoolctl import threadpool_limits  # noqa: E402

from models import BGMMPolicy, StudentTMixture, TMixtureConditioner, renyi2  # noqa: E402
from models._validation import logsumexp  # noqa: E402

__all__ = ["synthetic_policy", "renyi2_pair_loop", "main"]

DX = DU = 7
N_COMPONENTS = 20


def synthetic_policy(rng: np.random.Generator, n_per_cluster: int = 150) -> BGMMPolicy:
    """A fitted 20-component BGMM policy on 14-D synthetic state-action data."""
    centers = rng.uniform(-3.0, 3.0, (N_COMPONENTS, DX))
    X = np.concatenate([c + 0.3 * rng.standard_normal((n_per_cluster, DX)) for c in centers])
    W = rng.standard_normal((DX, DU)) / math.sqrt(DX)
    U = np.tanh(X @ W) + 0.05 * rng.standard_normal((len(X), DU))
    return BGMMPolicy(N_COMPONENTS, random_state=0, max_iter=300).fit(X, U)


def renyi2_pair_loop(w: np.ndarray, mu: np.ndarray, cov: np.ndarray) -> float:
    """H2 = -log Σ_i Σ_j w_i w_j N(μ_i | μ_j, Σ_i + Σ_j), one Cholesky per pair (plain loop)."""
    k, d = mu.shape
    terms = []
    for i in range(k):
        for j in range(i, k):
            chol = np.linalg.cholesky(cov[i] + cov[j])
            y = np.linalg.solve(chol, mu[i] - mu[j])
            log_n = -0.5 * (d * math.log(2 * math.pi) + 2.0 * np.sum(np.log(np.diag(chol))) + y @ y)
            terms.append(math.log(w[i]) + math.log(w[j]) + (0.0 if i == j else math.log(2.0)) + log_n)
    return -float(logsumexp(np.array(terms)))


def baseline_h2(gmm, x: np.ndarray) -> float:
    cond = gmm.condition(np.arange(DX), x)
    return renyi2_pair_loop(cond.priors, cond.means, cond.covariances)


def fast_h2(policy_or_conditioner, x: np.ndarray, part: str = "epistemic"):
    return renyi2(policy_or_conditioner.condition(x).moment_matched(part))


def median_time(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and CPU (process) time of ``fn()`` over ``repeats`` runs."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def per_state(times: tuple[float, float], n: int) -> tuple[float, float]:
    return times[0] / n, times[1] / n


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--single-states", type=int, default=50, help="states per run for the one-at-a-time fast path")
    ap.add_argument("--baseline-states", type=int, default=50)
    ap.add_argument("--baseline-repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    try:
        import gmr
    except ImportError as exc:  # the baseline needs it
        raise SystemExit("bench_policy needs gmr (pip install gmr) for the baseline") from exc

    threadpool_limits(limits=1, user_api="blas")  # tiny matrices: threads only add contention
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    policy = synthetic_policy(rng)
    fit_s = time.perf_counter() - t0
    joint = policy.predictive_
    k = joint.n_components
    mm_joint = joint.moment_matched()
    ref = gmr.GMM(n_components=k, priors=mm_joint.weights, means=mm_joint.means, covariances=mm_joint.covariances)

    # Query states: around the data and beyond it (the active-learning query space).
    X = rng.uniform(-4.0, 4.0, (args.batch, DX))
    Xs = X[: args.single_states]
    Xb = X[: args.baseline_states]

    fast_h2(policy, X)  # warm-up
    t_single = per_state(median_time(lambda: [fast_h2(policy, x) for x in Xs], args.repeats), len(Xs))
    t_batch = per_state(median_time(lambda: fast_h2(policy, X), args.repeats), len(X))
    # Neighbouring states in a batch (a grid row, a path) let renyi2 skip pairs that are
    # negligible throughout a block: states along a segment through two clusters.
    c0, c1 = policy.bgmm_.means_[0, :DX], policy.bgmm_.means_[1, :DX]
    X_path = c0 + np.linspace(-0.5, 1.5, len(X))[:, None] * (c1 - c0)
    t_path = per_state(median_time(lambda: fast_h2(policy, X_path), args.repeats), len(X))
    t_cond = per_state(median_time(lambda: policy.condition(X), args.repeats), len(X))
    cond = policy.condition(X)
    t_mm = per_state(median_time(lambda: cond.moment_matched("epistemic"), args.repeats), len(X))
    mm = cond.moment_matched("epistemic")
    t_h2 = per_state(median_time(lambda: renyi2(mm), args.repeats), len(X))
    t_base = per_state(median_time(lambda: [baseline_h2(ref, x) for x in Xb], args.baseline_repeats), len(Xb))
    t_gmr = per_state(
        median_time(lambda: [ref.condition(np.arange(DX), x) for x in Xb], args.baseline_repeats), len(Xb)
    )

    # -- correctness -----------------------------------------------------------------
    fast = renyi2(mm[: len(Xb)])
    loop = np.array([renyi2_pair_loop(mm.weights[b], mm.means[b], mm.covariances[b]) for b in range(len(Xb))])
    d_h2 = np.max(np.abs(fast - loop))
    d_means = max(np.max(np.abs(cond.means[b] - ref.condition(np.arange(DX), x).means)) for b, x in enumerate(Xb))
    # Gaussian limit: the t conditional differs from GMR by O(δ²/ν) in the scales, so use
    # states near the data (δ² ~ Dx) for this check.
    big_dof = 1e7
    gauss = TMixtureConditioner(
        StudentTMixture(mm_joint.weights, mm_joint.means, mm_joint.covariances, np.full(k, big_dof)), DX
    )
    data_states = policy.bgmm_.means_[:, :DX] + 0.3 * rng.standard_normal((N_COMPONENTS, DX))
    lim = gauss.condition(data_states)
    d_limit = np.max(np.abs(renyi2(lim.moment_matched("total")) - np.array([baseline_h2(ref, x) for x in data_states])))
    delta2_over_nu = np.max(np.sum(lim.weights * lim.mahalanobis2, axis=1)) / big_dof

    us = 1e6
    print(f"BGMM policy: Dx = Du = {DX}, {k} components kept of {N_COMPONENTS} (fit {fit_s:.2f} s); BLAS 1 thread")
    print(f"medians of {args.repeats} runs (baseline: {args.baseline_repeats} runs of {len(Xb)} states)")
    print(f"{'method':<58} {'µs/state':>9} {'CPU µs/st':>10} {'vs baseline (CPU)':>18}")
    rows = [
        (f"fast, one state at a time ({len(Xs)} states)", t_single),
        (f"fast, batch of {len(X)}", t_batch),
        (f"fast, batch of {len(X)} neighbouring states (a path)", t_path),
        ("  of which condition", t_cond),
        ("  of which moment_matched('epistemic')", t_mm),
        ("  of which renyi2 (pair eigenbases)", t_h2),
        ("baseline: gmr condition + pair-loop Cholesky H2", t_base),
        ("  of which gmr GMM.condition", t_gmr),
    ]
    for name, (wall, cpu) in rows:
        print(f"{name:<58} {wall * us:>9.1f} {cpu * us:>10.1f} {t_base[1] / cpu:>17.1f}x")
    print()
    print(f"max |H2 fast - H2 pair loop|, epistemic, same mixtures ({len(Xb)} states): {d_h2:.1e}")
    print(f"max |conditional means fast - gmr| ({len(Xb)} states):                    {d_means:.1e}")
    print(
        f"max |H2 fast - baseline|, Gaussian limit (dofs {big_dof:.0e}), total, {N_COMPONENTS} states near the data: "
        f"{d_limit:.1e} (expected O(δ²/ν) = {delta2_over_nu:.1e})"
    )
    for label, col in (("wall", 0), ("CPU", 1)):
        met = t_batch[col] * us < 20 and t_base[col] / t_single[col] >= 10 and t_base[col] / t_batch[col] >= 10
        print(f"targets (batch < 20 µs/state, >= 10x baseline per state), {label} time: {'met' if met else 'MISSED'}")


if __name__ == "__main__":
    main()

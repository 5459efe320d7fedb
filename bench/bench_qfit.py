"""Timing of :class:`planner.qfit.ReverseKLFit` on synthetic information-density targets.

The target is the shape of math.md §6 written directly in CasADi SX:

    log p̃(x; p) = H2(p_ep(u | x; p)) + β log N(x | (a+b)/2, diag((b-a)²/12))

with ``p_ep`` the moment-matched epistemic mixture of a random Student-t
policy with ``J`` components (gate ``w_j(x)``, means ``b_j + A_j (x - m_j)``,
covariances ``e_j(x) ν_c/(ν_c-2) S_s,j``), H2 evaluated with the pair
eigenbases of math.md §5b. The policy's gate weights, input means, input
whitening factors and regressions are the NLP parameters ``p``; the Schur
complements ``S_s,j`` and dofs are fixed.

Run from the repository root: ``PYTHONPATH=. python bench/bench_qfit.py``
(``--full`` adds the slow cases). Prints construction time and cold /
warm-started fit times; CPU time is reported because the machine is shared.
"""

from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import numpy as np
from scipy.linalg import eigh

from planner.qfit import ReverseKLFit

__all__ = ["synthetic_target", "main"]


def synthetic_target(
    dx: int, du: int, n_policy: int, rng: np.random.Generator, beta: float = 1.0
) -> tuple[ca.Function, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Random information-density target ``f(x, p)`` over the box ``[-1, 1]^dx``.

    Returns:
        ``(f, p_value, (low, high))``.
    """
    low, high = -np.ones(dx), np.ones(dx)
    n_tri = dx * (dx + 1) // 2
    per = 1 + dx + n_tri + du + du * dx
    x = ca.SX.sym("x", dx)
    p = ca.SX.sym("p", n_policy * per)

    dof = rng.uniform(5.0, 15.0, n_policy)  # ν'_j
    nu_c = dof + dx
    mm = nu_c / (nu_c - 2.0)
    schur = []
    for _ in range(n_policy):
        a = rng.standard_normal((du, du)) * 0.1
        schur.append(a @ a.T + 0.02 * np.eye(du))

    rows, cols = np.tril_indices(dx, -1)
    log_gate, means, scal = [], [], []
    for j in range(n_policy):
        blk = p[j * per : (j + 1) * per]
        log_pi = blk[0]
        m = blk[1 : 1 + dx]
        tri = blk[1 + dx : 1 + dx + n_tri]
        b = blk[1 + dx + n_tri : 1 + dx + n_tri + du]
        a = ca.reshape(blk[1 + dx + n_tri + du :], du, dx)
        w = ca.SX.zeros(dx, dx)  # whitening factor W_j = chol((S^ii)^-1)ᵀ, lower
        for i in range(dx):
            w[i, i] = ca.exp(tri[i])
        for t, (i, k) in enumerate(zip(rows, cols)):
            w[int(i), int(k)] = tri[dx + t]
        r = x - m
        d2 = ca.sumsqr(ca.mtimes(w, r))
        logdet_s = -2.0 * ca.sum1(tri[:dx])
        log_st = (
            math.lgamma(0.5 * (dof[j] + dx))
            - math.lgamma(0.5 * dof[j])
            - 0.5 * dx * math.log(dof[j] * math.pi)
            - 0.5 * logdet_s
            - 0.5 * (dof[j] + dx) * ca.log(1.0 + d2 / dof[j])
        )
        log_gate.append(log_pi + log_st)
        means.append(b + ca.mtimes(a, r))
        scal.append(mm[j] * (d2 / nu_c[j] + 1e-9))
    gate = ca.vertcat(*log_gate)
    log_w = gate - ca.logsumexp(gate)

    terms = []
    for i in range(n_policy):
        for j in range(i, n_policy):
            vals, vecs = eigh(schur[j], schur[i])  # S_j v = λ S_i v, Vᵀ S_i V = I
            logdet_i = float(np.linalg.slogdet(schur[i])[1])
            d = means[i] - means[j]
            proj = ca.mtimes(ca.DM(vecs.T), d)
            denom = scal[i] + scal[j] * ca.DM(vals)
            maha = ca.sum1(proj * proj / denom)
            logdet = logdet_i + ca.sum1(ca.log(denom))
            mult = 0.0 if i == j else math.log(2.0)
            terms.append(
                log_w[i] + log_w[j] + mult - 0.5 * (du * math.log(2 * math.pi) + logdet + maha)
            )
    h2 = -ca.logsumexp(ca.vertcat(*terms))
    centre, var = 0.5 * (low + high), (high - low) ** 2 / 12.0
    log_sim = -0.5 * ca.sum1((x - centre) ** 2 / var)
    f = ca.Function("info_density", [x, p], [h2 + beta * log_sim], ["x", "p"], ["log_p"])

    p_value = np.empty((n_policy, per))
    p_value[:, 0] = np.log(rng.dirichlet(np.ones(n_policy)))
    p_value[:, 1 : 1 + dx] = rng.uniform(-0.8, 0.8, (n_policy, dx))
    tri_v = np.zeros((n_policy, n_tri))
    tri_v[:, :dx] = np.log(1.0 / rng.uniform(0.15, 0.4, (n_policy, dx)))
    tri_v[:, dx:] = rng.normal(0.0, 0.5, (n_policy, n_tri - dx))
    p_value[:, 1 + dx : 1 + dx + n_tri] = tri_v
    p_value[:, 1 + dx + n_tri :] = rng.normal(0.0, 0.5, (n_policy, du + du * dx))
    return f, p_value.reshape(-1), (low, high)


def _perturb(p_value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return p_value + rng.normal(0.0, 0.05, p_value.shape)


def _timed_fit(fitter: ReverseKLFit, p_value: np.ndarray, init=None):
    cpu = time.process_time()
    res = fitter.fit(p_value, init=init)
    return res, time.process_time() - cpu


def bench_case(
    dx: int, du: int, n_policy: int, k: int, hessian: str, max_iter: int, repeats: int = 3
) -> None:
    """Print construction time and cold / warm-started fit times (CPU and wall)."""
    rng = np.random.default_rng(1)
    f, p_value, box = synthetic_target(dx, du, n_policy, rng)
    t0 = time.perf_counter()
    fitter = ReverseKLFit(f, dx, n_components=k, n_draws=16, bounds=box, hessian=hessian, max_iter=max_iter)
    t_build = time.perf_counter() - t0
    cold, cold_cpu = _timed_fit(fitter, p_value)
    warm, prev, p_cur = [], cold, p_value
    for _ in range(repeats):
        p_cur = _perturb(p_cur, rng)
        prev, cpu = _timed_fit(fitter, p_cur, init=prev.q)
        warm.append((prev, cpu))
    print(
        f"dim {dx}, K={k}, J={n_policy}, f={f.n_instructions()} SX instr, {hessian}, max_iter={max_iter}: "
        f"construct {t_build:.1f} s | cold {cold_cpu:.2f} s CPU ({cold.seconds:.2f} wall), "
        f"{cold.iterations} it, KL {cold.kl_history[0]:.3f} -> {cold.kl:.3f} [{cold.status}] | "
        f"warm median {np.median([c for _, c in warm]):.2f} s CPU, "
        f"{int(np.median([r.iterations for r, _ in warm]))} it",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also the slow cases (7-D exact, 7-D long L-BFGS)")
    args = parser.parse_args()
    bench_case(2, 1, 4, 6, "exact", 200)
    bench_case(2, 1, 4, 6, "limited-memory", 200)
    bench_case(7, 1, 20, 10, "limited-memory", 15)
    bench_case(7, 1, 20, 10, "limited-memory", 30)
    if args.full:
        bench_case(7, 1, 20, 10, "limited-memory", 200, repeats=1)
        bench_case(7, 1, 5, 4, "exact", 200, repeats=1)
        bench_case(7, 1, 5, 4, "limited-memory", 200, repeats=1)


if __name__ == "__main__":
    main()

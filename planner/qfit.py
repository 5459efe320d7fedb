"""GMM approximation ``q(x)`` of an unnormalised log target by reverse KL (math.md §7).

The target ``log p̃(x; p)`` is a CasADi function of the point ``x`` and of the
policy's parameters ``p``. The fit minimises

    KL(q || p̃) = E_q[log q(x) - log p̃(x; p)]        (up to log of the normaliser)

over ``q(x) = Σ_m π_m N(x | μ_m, L_m L_mᵀ)``, estimated with fixed draws
``ε_mn`` (common random numbers, ``m = 1..K``, ``n = 1..N``):

    x_mn = μ_m + L_m ε_mn
    KL ≈ Σ_m π_m (1/N) Σ_n [log q(x_mn) - log p̃(x_mn; p)]
    log q(x) = logsumexp_j [log π_j + log N(x | μ_j, L_j L_jᵀ)]
    π = softmax(logits),  L_m lower-triangular with diagonal exp(log-diagonal)

The draws are standard normal, then centred and whitened per component
(``(1/N) Σ_n ε_mn = 0``, ``(1/N) Σ_n ε_mn ε_mnᵀ = I``), see
:func:`_moment_matched_draws`: with raw draws the fit stretches q along the
directions the draws under-sample; standardised, a Gaussian target is
recovered exactly.

The estimate is deterministic and smooth in (μ, L, logits), so IPOPT (or
L-BFGS-B) solves it.
The NLP is built once per :class:`ReverseKLFit` with ``p`` as an NLP parameter
and reused by every :meth:`ReverseKLFit.fit` (warm start: pass the previous
``q`` as ``init``). Each fit has two phases on the same solver: (1) weights
frozen at the initial ones (logits fixed through ``lbx = ubx``), so components
far from the mass cannot die before they move; (2) weights free.

Bounds: the log-diagonal of every ``L_m`` is kept ``≥ log(min_std)``;
``L_m,ii`` is the conditional std of ``x_i`` given ``x_<i`` under component
``m``, so no coordinate collapses along the Cholesky order. With a box
``bounds=(low, high)`` the means stay inside the box and the log-diagonal is
also kept ``≤ log(max(high - low))`` (a safeguard against diffusing away).
Logits stay within 30 of the largest one (which is pinned: softmax is
shift-invariant).

Two optimisers, by ``hessian``:

* ``"exact"``: IPOPT with the exact Hessian, formed by the chain rule
  (:func:`_chain_rule_hessian`: the target's D×D Hessian per draw, then a
  cheap quadratic surrogate differentiated in the mixture parameters).
  A solve ending with one of :data:`ACCEPTABLE_STATUSES`
  (``Solve_Succeeded``, ``Solved_To_Acceptable_Level``,
  ``Maximum_Iterations_Exceeded``, ``Search_Direction_Becomes_Too_Small``)
  is accepted; any other status (``Invalid_Number_Detected``, restoration
  failure, ...) raises :class:`~models.errors.SolverError` naming it.
* ``"limited-memory"``: scipy's L-BFGS-B on the objective and its gradient
  (one CasADi call for both). Every termination is accepted (converged,
  iteration limit, a line search that cannot progress); a non-finite
  objective or gradient raises :class:`~models.errors.SolverError`.

Either way a phase keeps the better of its start and end point (so
``kl_history`` never increases), the status is recorded in
:attr:`QFitResult.status`, and a non-finite objective at the solution raises.

Measured on the query targets (``bench/bench_query.py``; CPU seconds on a
shared 2-core machine):

* 2-D task (K = 6, N = 8, 8 policy components): exact, 81 iterations,
  0.51 s cold (CasADi's own Hessian of the expanded NLP: 1.15 s for the same
  iterates, its construction 3.1 s against 0.5 s). L-BFGS-B (200 + 200) ends in
  a worse local optimum there (KL 1.83 against 1.60, 0.28 s) but in a better
  one on the synthetic 2-D target of ``bench/bench_qfit.py`` (0.44 against
  1.17): which local optimum each reaches depends on the target; exact
  Newton converges in fewer, costlier iterations.
* Panda (D = 7, K = 10, N = 8, 20 policy components, a 50k-instruction
  target): with the vectorised ``batch_log_target`` on 2 threads one
  objective-and-gradient call takes ≈ 7 ms; 30 + 30 L-BFGS-B iterations
  take 0.8 s (``bench/bench_qfit.py``: 0.67 s, against 0.89 s on one thread
  and 1.82 s for the point function mapped over the draws and expanded, whose
  construction takes 12.1 s against 2.4 s) and reach KL -18.7 (IPOPT's limited-memory mode: -15.7 in
  2.9 s; 100 + 100 L-BFGS-B iterations: -20.3). The exact Hessian would cost
  ≈ 4 ms per draw. Hence the budget :data:`DEFAULT_MAX_ITER` and warm
  starts (the optimisation continues across active-learning iterations).

``hessian="auto"`` uses the exact Hessian up to :data:`AUTO_EXACT_MAX_DIM`
dimensions (and when the target has second derivatives) and L-BFGS-B above.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import Bounds, minimize

from models.entropy import renyi2
from models.errors import InvalidInputError, SolverError
from models.mixtures import GaussianMixture

__all__ = [
    "ACCEPTABLE_STATUSES",
    "AUTO_EXACT_MAX_DIM",
    "DEFAULT_MAX_ITER",
    "QFitResult",
    "ReverseKLFit",
]

#: IPOPT return statuses after which the iterate is kept (and the status recorded).
ACCEPTABLE_STATUSES: frozenset[str] = frozenset(
    {
        "Solve_Succeeded",
        "Solved_To_Acceptable_Level",
        "Maximum_Iterations_Exceeded",
        "Search_Direction_Becomes_Too_Small",
    }
)

#: Iterations per phase when ``max_iter=None``. Exact-Hessian (IPOPT) solves
#: converge well within the limit; L-BFGS-B ones are budgeted (about 13 ms
#: per iteration for the 7-D Panda target, see the module docstring).
DEFAULT_MAX_ITER: dict[str, int] = {"exact": 200, "limited-memory": 30}

#: ``hessian="auto"`` uses the exact Hessian for ``dim <= AUTO_EXACT_MAX_DIM``.
AUTO_EXACT_MAX_DIM: int = 4

_LOG_2PI = math.log(2.0 * math.pi)
#: Logits are kept within this distance of the (fixed) reference logit:
#: a weight ratio of e^-30 ≈ 1e-13 is dead for every practical purpose.
_LOGIT_RANGE = 30.0


@dataclass(frozen=True)
class QFitResult:
    """Outcome of one reverse-KL fit.

    Attributes:
        q: The fitted mixture.
        kl: Final estimate of ``KL(q || p̃)`` (up to ``log Z``) with the fixed draws.
        kl_history: The estimate after the initialisation, after the
            frozen-weights phase and (if weights are free) after the free phase.
        entropy: Quadratic Rényi entropy ``H2(q)`` (math.md §5).
        iterations: IPOPT iterations summed over the phases.
        status: IPOPT status of each phase, joined by ``"; "``.
        seconds: Wall time of the fit.
    """

    q: GaussianMixture
    kl: float
    kl_history: tuple[float, ...]
    entropy: float
    iterations: int
    status: str
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-serialisable dictionary (arrays as nested lists)."""
        return {
            "q": {
                "weights": np.asarray(self.q.weights).tolist(),
                "means": np.asarray(self.q.means).tolist(),
                "covariances": np.asarray(self.q.covariances).tolist(),
            },
            "kl": float(self.kl),
            "kl_history": [float(v) for v in self.kl_history],
            "entropy": float(self.entropy),
            "iterations": int(self.iterations),
            "status": self.status,
            "seconds": float(self.seconds),
        }


@dataclass(frozen=True)
class _Layout:
    """Where each block of the decision vector lives.

    ``w = [means (K·D, component-major) | chol (K·T) | logits (K)]`` with
    ``T = D(D+1)/2`` per component: the D log-diagonal entries, then the strict
    lower triangle row by row (``(1,0), (2,0), (2,1), ...``).
    """

    dim: int
    k: int
    tri: int = field(init=False)
    n_w: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tri", self.dim * (self.dim + 1) // 2)
        object.__setattr__(self, "n_w", self.k * (self.dim + self.tri + 1))

    @property
    def means(self) -> slice:
        return slice(0, self.k * self.dim)

    @property
    def chol(self) -> slice:
        start = self.k * self.dim
        return slice(start, start + self.k * self.tri)

    @property
    def logits(self) -> slice:
        return slice(self.n_w - self.k, self.n_w)

    def pack(self, q: GaussianMixture) -> np.ndarray:
        """Decision vector of a mixture (Cholesky factors, log-weights as logits)."""
        d, k = self.dim, self.k
        w = np.empty(self.n_w)
        w[self.means] = np.asarray(q.means, dtype=float).reshape(k * d)
        rows, cols = np.tril_indices(d, -1)
        chol = np.empty((k, self.tri))
        for m in range(k):
            cov = np.asarray(q.covariances[m], dtype=float)
            try:
                lm = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError as exc:
                raise InvalidInputError(
                    f"init covariance {m} is not positive definite"
                ) from exc
            chol[m, :d] = np.log(np.diag(lm))
            chol[m, d:] = lm[rows, cols]
        w[self.chol] = chol.reshape(-1)
        with np.errstate(divide="ignore"):
            logits = np.log(np.asarray(q.weights, dtype=float))
        logits -= logits.max()
        w[self.logits] = np.maximum(logits, -_LOGIT_RANGE)
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(weights (K,), means (K, D), chol factors (K, D, D))``."""
        d, k = self.dim, self.k
        means = np.asarray(w[self.means]).reshape(k, d)
        chol = np.asarray(w[self.chol]).reshape(k, self.tri)
        rows, cols = np.tril_indices(d, -1)
        factors = np.zeros((k, d, d))
        for m in range(k):
            factors[m][np.diag_indices(d)] = np.exp(chol[m, :d])
            factors[m][rows, cols] = chol[m, d:]
        logits = np.asarray(w[self.logits])
        weights = np.exp(logits - logits.max())
        return weights / weights.sum(), means, factors

    def mixture(self, w: np.ndarray) -> GaussianMixture:
        weights, means, factors = self.unpack(w)
        covariances = np.einsum("kij,klj->kil", factors, factors)
        return GaussianMixture(weights=weights, means=means, covariances=covariances)


def _moment_matched_draws(rng: np.random.Generator, k: int, d: int, n: int) -> np.ndarray:
    """Standard-normal draws ``(K, D, N)``, standardised per component.

    For each component the N draws are centred and whitened (symmetric
    inverse square root) so that ``(1/N) Σ_n ε_n = 0`` and
    ``(1/N) Σ_n ε_n ε_nᵀ = I`` exactly (needs ``N > D``; with ``N <= D`` they
    are only centred, and with ``N = 1`` left as drawn).

    Why: with raw draws the fixed-draw objective rewards stretching q along
    the directions in which the draws happen to be spread too little — for a
    Gaussian target it depends on ε only through these two moments, and its
    minimiser is off by ``L ε̄`` in the mean and by the sample covariance in
    the covariance (for D = 7, N = 16 the sample eigenvalues span about
    [0.1, 2.8], i.e. stds off by up to 3×). With standardised draws a
    Gaussian target is recovered exactly, and the estimate stays unbiased to
    second order for smooth targets.
    """
    eps = rng.standard_normal((k, d, n))
    if n == 1:
        return eps
    eps = eps - eps.mean(axis=2, keepdims=True)
    if n <= d:
        return eps
    for m in range(k):
        cov = eps[m] @ eps[m].T / n
        vals, vecs = np.linalg.eigh(cov)
        eps[m] = (vecs / np.sqrt(vals)) @ vecs.T @ eps[m]
    return eps


def _lse(terms: list[ca.SX]) -> ca.SX:
    """log Σ exp(terms), shifted by the maximum (exact value and derivatives)."""
    top = terms[0]
    for t in terms[1:]:
        top = ca.fmax(top, t)
    acc = 0
    for t in terms:
        acc = acc + ca.exp(t - top)
    return top + ca.log(acc)


def _build_mixture_terms(layout: _Layout, eps: np.ndarray) -> ca.Function:
    """SX function ``w -> (X (D × K·N), coef (1 × K·N), E_q log q estimate)``.

    ``coef_mn = π_m / N`` so that ``Σ coef · f(X)`` is the cross term, and the
    third output is ``Σ_m π_m (1/N) Σ_n log q(x_mn)``. The own-component term
    uses ``L_m^{-1}(x_mn - μ_m) = ε_mn`` exactly.
    """
    d, k = layout.dim, layout.k
    n = eps.shape[2]
    w = ca.SX.sym("w", layout.n_w)
    means = [w[layout.means][m * d : (m + 1) * d] for m in range(k)]
    chol = w[layout.chol]
    rows, cols = np.tril_indices(d, -1)
    log_diag, inv_diag, lower = [], [], []
    for m in range(k):
        block = chol[m * layout.tri : (m + 1) * layout.tri]
        log_diag.append(block[:d])
        inv_diag.append([ca.exp(-block[i]) for i in range(d)])
        lm = ca.SX.zeros(d, d)
        for i in range(d):
            lm[i, i] = ca.exp(block[i])
        for t, (i, j) in enumerate(zip(rows, cols)):
            lm[int(i), int(j)] = block[d + t]
        lower.append(lm)
    logits = w[layout.logits]
    log_pi = logits - _lse([logits[m] for m in range(k)])
    pi = ca.exp(log_pi)

    # Log-normaliser of each component: -Σ log L_ii - D/2 log 2π.
    log_norm = [-ca.sum1(log_diag[j]) - 0.5 * d * _LOG_2PI for j in range(k)]
    points, coefs = [], []
    expected_log_q = 0
    for m in range(k):
        xs = ca.repmat(means[m], 1, n) + ca.mtimes(lower[m], ca.DM(eps[m]))
        points.append(xs)
        coefs.append(ca.repmat(pi[m] / n, 1, n))
        own_sq = np.sum(eps[m] ** 2, axis=0)
        # log q(x_mn) = own_mn + log(1 + Σ_{j≠m} exp(t_jmn - own_mn)), where
        # own_mn = log π_m + log N(x_mn | μ_m, Σ_m) = log π_m + log_norm_m - ½|ε_mn|²
        # and t_jmn - own_mn = (logit_j - logit_m) + (log_norm_j - log_norm_m)
        #                      - ½ |L_j⁻¹(x_mn - μ_j)|² + ½ |ε_mn|².
        row_sum = n * (log_pi[m] + log_norm[m]) - 0.5 * float(np.sum(own_sq))
        offsets = {j: logits[j] - logits[m] + log_norm[j] - log_norm[m] for j in range(k) if j != m}
        for c in range(n if k > 1 else 0):
            x = xs[:, c]
            acc_exp = 0
            for j, offset in offsets.items():
                # Forward substitution L_j z = x - μ_j.
                r = x - means[j]
                z: list[ca.SX] = []
                quad = 0
                for i in range(d):
                    acc = r[i]
                    for jj in range(i):
                        acc = acc - lower[j][i, jj] * z[jj]
                    zi = acc * inv_diag[j][i]
                    z.append(zi)
                    quad = quad + zi * zi
                # Within the std bounds the exponent stays far below overflow
                # (|logit_j - logit_m| <= 30, D·log(max_std/min_std), ½|ε|²).
                acc_exp = acc_exp + ca.exp(offset - 0.5 * quad + 0.5 * float(own_sq[c]))
            row_sum = row_sum + ca.log1p(acc_exp)
        expected_log_q = expected_log_q + pi[m] / n * row_sum
    return ca.Function(
        "qfit_mixture_terms",
        [w],
        [ca.horzcat(*points), ca.horzcat(*coefs), expected_log_q],
        ["w"],
        ["X", "coef", "elogq"],
    )


def _chain_rule_hessian(
    terms: ca.Function, log_target: ca.Function, layout: _Layout, n_points: int, n_params: int
) -> ca.Function:
    """The exact Hessian of the fixed-draw KL through the chain rule, as IPOPT's ``hess_lag``.

    With ``X(w)`` the draws, ``c(w)`` their coefficients and ``f`` the target,
    the objective is ``KL(w) = E_q log q(w) - Σ_c c_c(w) f(X_c(w))``. Its
    Hessian at ``w0`` equals that of the surrogate

        S(w) = E_q log q(w) - Σ_c c_c(w) T_c(X_c(w)),
        T_c(X) = f_c + g_cᵀ (X - X0_c) + ½ (X - X0_c)ᵀ H_c (X - X0_c)

    with ``X0 = X(w0)`` and ``(f_c, g_c, H_c)`` the value, gradient and
    Hessian of ``f`` at ``X0_c`` (``T_c - f = o(|X - X0_c|²)``, so the two
    agree to second order in ``w``). The target's own Hessian is then taken
    once per draw in its D coordinates, and only the cheap surrogate is
    differentiated twice in the K(D + D(D+1)/2 + 1) mixture parameters —
    instead of the whole mapped target in every one of them (measured in
    ``bench/bench_qfit.py``).

    Signature as CasADi's ``hess_lag``: ``(w, p, lam_f, lam_g[0]) -> triu(∇²_w (lam_f · KL))``.
    """
    d = layout.dim
    x = ca.SX.sym("x", d)
    p = ca.SX.sym("p", n_params)
    fx = log_target(x, p) if log_target.n_in() == 2 else log_target(x)
    hess_x, grad_x = ca.hessian(fx, x)
    fgh = ca.Function("qfit_target_fgh", [x, p], [fx, grad_x, ca.reshape(hess_x, d * d, 1)]).map(n_points)

    w = ca.SX.sym("w", layout.n_w)
    x0 = ca.SX.sym("x0", d, n_points)
    f0 = ca.SX.sym("f0", 1, n_points)
    g0 = ca.SX.sym("g0", d, n_points)
    h0 = ca.SX.sym("h0", d * d, n_points)
    points, coef, elogq = terms(w)
    surrogate = elogq
    for c in range(n_points):
        dx = points[:, c] - x0[:, c]
        hc = ca.reshape(h0[:, c], d, d)
        taylor = f0[0, c] + ca.dot(g0[:, c], dx) + 0.5 * ca.dot(dx, ca.mtimes(hc, dx))
        surrogate = surrogate - coef[0, c] * taylor
    hess_s = ca.Function(
        "qfit_surrogate_hess", [w, x0, f0, g0, h0], [ca.triu(ca.hessian(surrogate, w)[0])]
    )

    wm = ca.MX.sym("w", layout.n_w)
    pm = ca.MX.sym("p", n_params)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", 0)
    xm = terms(wm)[0]
    fm, gm, hm = fgh(xm, pm)
    out = lam_f * hess_s(wm, xm, fm, gm, hm)
    return ca.Function("qfit_hess_lag", [wm, pm, lam_f, lam_g], [out], ["x", "p", "lam_f", "lam_g"], ["hess"])


def _validate_batch(batch: Any, dim: int, n_points: int, n_params: int) -> ca.Function | None:
    if batch is None:
        return None
    if not isinstance(batch, ca.Function) or batch.n_in() != 2 or batch.n_out() != 1:
        raise InvalidInputError("batch_log_target must be a casadi.Function F(X, p) -> (1, K·N)")
    if batch.size_in(0) != (dim, n_points) or batch.size_out(0) != (1, n_points):
        raise InvalidInputError(
            f"batch_log_target must map a ({dim}, {n_points}) matrix to a (1, {n_points}) row, got "
            f"{batch.size_in(0)} -> {batch.size_out(0)}"
        )
    if batch.numel_in(1) != n_params:
        raise InvalidInputError(
            f"batch_log_target's parameter input has {batch.numel_in(1)} entries, log_target's {n_params}"
        )
    return batch


def _validate_target(log_target: Any, dim: int, n_params: int | None) -> int:
    if not isinstance(log_target, ca.Function):
        raise InvalidInputError(
            f"log_target must be a casadi.Function f(x, p) -> scalar, got {type(log_target).__name__}"
        )
    if log_target.n_in() not in (1, 2) or log_target.n_out() != 1:
        raise InvalidInputError(
            "log_target must have inputs (x,) or (x, p) and one output, got "
            f"{log_target.n_in()} inputs and {log_target.n_out()} outputs"
        )
    if log_target.size_in(0) != (dim, 1):
        raise InvalidInputError(
            f"log_target's first input must be a ({dim}, 1) column, got {log_target.size_in(0)}"
        )
    if log_target.size_out(0) != (1, 1):
        raise InvalidInputError(
            f"log_target must return a scalar, got shape {log_target.size_out(0)}"
        )
    inferred = log_target.numel_in(1) if log_target.n_in() == 2 else 0
    if log_target.n_in() == 2 and log_target.size2_in(1) != 1 and log_target.size1_in(1) != 0:
        raise InvalidInputError(
            f"log_target's parameter input must be a column, got {log_target.size_in(1)}"
        )
    if n_params is not None and n_params != inferred:
        raise InvalidInputError(
            f"n_params={n_params} but log_target's parameter input has {inferred} entries"
        )
    return inferred


class ReverseKLFit:
    """Reverse-KL Gaussian-mixture fit of an unnormalised log target (math.md §7).

    The NLP (objective above, variables ``w = [μ, chol, logits]``, parameter
    ``p``) and its IPOPT solver are built once here; :meth:`fit` only solves.

    Args:
        log_target: ``f(x (dim,), p (n_params,)) -> log p̃(x; p)`` (scalar), or
            ``f(x) -> scalar`` when there are no parameters. It is mapped over
            the K·N draws and the NLP expanded to SX (a ``casadi.Callback``
            inside works too, with its own derivatives or finite differences;
            use ``hessian="limited-memory"`` for it).
        dim: Dimension D of ``x``.
        n_components: Number K of mixture components (≥ 1).
        n_draws: Number N of fixed draws per component (≥ 1; ``N > D`` for
            the standardisation of :func:`_moment_matched_draws`).
        seed: Seeds the draws ``ε`` (see :attr:`draws`) and the default
            initialisation; the same seed gives identical fits.
        n_params: Length of ``p``; inferred from ``log_target`` when ``None``
            (and checked against it otherwise).
        bounds: Optional box ``(low (D,), high (D,))``: means stay inside it,
            stds stay below its largest side, and it is the default
            initialisation region.
        min_std: Lower bound on every Cholesky diagonal entry ``L_m,ii``.
        max_iter: IPOPT iteration limit per phase; ``None`` for
            :data:`DEFAULT_MAX_ITER` of the Hessian mode.
        hessian: ``"exact"``, ``"limited-memory"`` or ``"auto"`` (exact for
            ``dim <= AUTO_EXACT_MAX_DIM``).
        free_weights: Run the second (free-weights) phase.
        tol: IPOPT tolerance.
        batch_log_target: Optional ``F(X (dim, K·N), p) -> (1, K·N)``, the same
            target at every column (e.g. :meth:`planner.target.Target.batch_function`).
            When given, the objective and its gradient evaluate it — one
            vectorised MX graph instead of K·N copies of the point function
            (the exact Hessian still comes from ``log_target``, see
            :func:`_chain_rule_hessian`).

    Attributes:
        hessian: The resolved Hessian mode (``"auto"`` replaced).
        max_iter: The resolved iteration limit per phase.
        construction_seconds: Wall time of building the NLP and solver.

    Raises:
        InvalidInputError: On a malformed argument.
    """

    def __init__(
        self,
        log_target: ca.Function,
        dim: int,
        n_components: int = 6,
        n_draws: int = 16,
        seed: int = 0,
        n_params: int | None = None,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
        min_std: float = 1e-3,
        max_iter: int | None = None,
        hessian: str = "auto",
        free_weights: bool = True,
        tol: float = 1e-6,
        batch_log_target: ca.Function | None = None,
    ) -> None:
        t0 = time.perf_counter()
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise InvalidInputError(f"dim must be a positive integer, got {dim!r}")
        if not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise InvalidInputError(f"n_components must be an integer >= 1, got {n_components!r}")
        if not isinstance(n_draws, (int, np.integer)) or n_draws < 1:
            raise InvalidInputError(f"n_draws must be an integer >= 1, got {n_draws!r}")
        if not (np.isfinite(min_std) and min_std > 0):
            raise InvalidInputError(f"min_std must be a positive finite number, got {min_std!r}")
        if max_iter is not None and (not isinstance(max_iter, (int, np.integer)) or max_iter < 1):
            raise InvalidInputError(f"max_iter must be an integer >= 1 or None, got {max_iter!r}")
        if not (np.isfinite(tol) and tol > 0):
            raise InvalidInputError(f"tol must be a positive finite number, got {tol!r}")
        if hessian not in ("exact", "limited-memory", "auto"):
            raise InvalidInputError(
                f"hessian must be 'exact', 'limited-memory' or 'auto', got {hessian!r}"
            )
        self.dim = int(dim)
        self.n_components = int(n_components)
        self.n_draws = int(n_draws)
        self.seed = int(seed)
        self.n_params = _validate_target(log_target, self.dim, n_params)
        self._batch = _validate_batch(batch_log_target, self.dim, self.n_components * self.n_draws, self.n_params)
        self.min_std = float(min_std)
        self.free_weights = bool(free_weights)
        self.tol = float(tol)
        self._auto_hessian = hessian == "auto"
        self._max_iter_given = max_iter is not None
        if hessian == "auto":
            hessian = "exact" if self.dim <= AUTO_EXACT_MAX_DIM else "limited-memory"
        self.hessian = hessian
        if max_iter is None:
            max_iter = DEFAULT_MAX_ITER[hessian]
        self.max_iter = int(max_iter)
        self.bounds = self._check_box(bounds, "bounds") if bounds is not None else None

        self._layout = _Layout(self.dim, self.n_components)
        rng = np.random.default_rng(self.seed)
        #: Fixed draws ε, shape (K, D, N).
        self._eps = _moment_matched_draws(rng, self.n_components, self.dim, self.n_draws)
        self._build(log_target)
        self.construction_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self, log_target: ca.Function) -> None:
        layout = self._layout
        k, n = self.n_components, self.n_draws
        terms = _build_mixture_terms(layout, self._eps)
        w = ca.MX.sym("w", layout.n_w)
        p = ca.MX.sym("p", self.n_params)
        x_all, coef, elogq = terms(w)
        if self._batch is not None:
            f_vals = self._batch(x_all, p)
        else:
            fmap = log_target.map(k * n)
            f_vals = fmap(x_all, p) if log_target.n_in() == 2 else fmap(x_all)
        kl = elogq - ca.dot(coef, f_vals)
        kl_fn = ca.Function("qfit_kl", [w, p], [kl], ["w", "p"], ["kl"])
        expand = False
        if self._batch is None:
            try:
                kl_fn = kl_fn.expand()
                expand = True
            except RuntimeError:
                pass  # e.g. a Callback inside: keep the MX graph.
        self.expanded = expand
        self._kl_fn = kl_fn

        ws = (ca.SX if expand else ca.MX).sym("w", layout.n_w)
        ps = (ca.SX if expand else ca.MX).sym("p", self.n_params)
        kl_sym = kl_fn(ws, ps)
        self.chain_rule_hessian = False
        hess_lag = None
        if self.hessian == "exact":
            try:
                hess_lag = _chain_rule_hessian(terms, log_target, layout, k * n, self.n_params)
                self.chain_rule_hessian = True
            except RuntimeError as exc:  # no second derivatives, e.g. a Callback inside
                if not self._auto_hessian:
                    raise InvalidInputError(
                        "hessian='exact' needs the second derivatives of log_target, which CasADi "
                        f"cannot form ({str(exc).splitlines()[0]}); use hessian='limited-memory'"
                    ) from exc
                self.hessian = "limited-memory"
                if not self._max_iter_given:
                    self.max_iter = DEFAULT_MAX_ITER["limited-memory"]
        if self.hessian == "exact":
            opts: dict[str, Any] = {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": self.tol,
                "ipopt.max_iter": self.max_iter,
                "hess_lag": hess_lag,
            }
            self._solver = ca.nlpsol("qfit", "ipopt", {"x": ws, "p": ps, "f": kl_sym}, opts)
            self._fg = None
        else:
            # scipy's L-BFGS-B on the objective and its gradient in one call:
            # measured on the Panda target (K = 10, N = 8, one thread), 30 + 30
            # iterations take 1.2 s and reach KL -18.7, where IPOPT's limited-memory
            # mode takes 2.9 s to reach -15.7 (it calls the gradient twice per iteration).
            self._fg = ca.Function("qfit_kl_grad", [ws, ps], [kl_sym, ca.gradient(kl_sym, ws)])
            self._solver = None

        # Bounds on the log-diagonal of every Cholesky factor.
        self._log_std_lb = math.log(self.min_std)
        self._log_std_ub = (
            math.log(float(np.max(self.bounds[1] - self.bounds[0])))
            if self.bounds is not None
            else math.inf
        )

    # ------------------------------------------------------------- utilities
    def _check_box(self, box: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
        try:
            low, high = box
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"{name} must be a pair (low, high)") from exc
        low = np.asarray(low, dtype=float).reshape(-1)
        high = np.asarray(high, dtype=float).reshape(-1)
        if low.shape != (self.dim,) or high.shape != (self.dim,):
            raise InvalidInputError(
                f"{name} must be two arrays of length {self.dim}, got {low.shape} and {high.shape}"
            )
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise InvalidInputError(f"{name} must be finite")
        if np.any(high <= low):
            raise InvalidInputError(f"{name}: every high must exceed low, got {low} and {high}")
        return low, high

    def _check_p(self, p_value: Any) -> np.ndarray:
        p = np.asarray([] if p_value is None else p_value, dtype=float).reshape(-1)
        if p.shape != (self.n_params,):
            raise InvalidInputError(
                f"p_value must have {self.n_params} entries, got {p.size}"
            )
        if not np.all(np.isfinite(p)):
            raise InvalidInputError("p_value contains NaN or infinite entries")
        return p

    def _check_init(self, init: Any) -> GaussianMixture:
        if not isinstance(init, GaussianMixture):
            raise InvalidInputError(
                f"init must be a GaussianMixture, got {type(init).__name__}"
            )
        means = np.asarray(init.means)
        if means.shape != (self.n_components, self.dim):
            raise InvalidInputError(
                f"init must have {self.n_components} components of dimension {self.dim}, "
                f"got means of shape {means.shape}"
            )
        return init

    @property
    def draws(self) -> np.ndarray:
        """The fixed draws ε (standardised per component), shape ``(K, N, D)`` (a copy)."""
        return np.transpose(self._eps, (0, 2, 1)).copy()

    def kl_estimate(self, q: GaussianMixture, p_value: np.ndarray) -> float:
        """The objective ``Σ_m π_m (1/N) Σ_n [log q(x_mn) - f(x_mn, p)]`` at ``q``.

        ``x_mn = μ_m + chol(Σ_m) ε_mn`` with the fixed draws :attr:`draws`.
        """
        w = self._layout.pack(self._check_init(q))
        return float(self._kl_fn(w, self._check_p(p_value)))

    def init_from_bounds(
        self, low: np.ndarray, high: np.ndarray, rng: np.random.Generator
    ) -> GaussianMixture:
        """Spread K equal-weight components over the box ``[low, high]``.

        Means: a Latin hypercube (one mean per stratum of every axis, at a
        random position inside it). Covariances: diagonal with std
        ``(high - low) / (2 K^(1/D))`` per axis (clipped below by ``min_std``).
        """
        low, high = self._check_box((low, high), "init box")
        k, d = self.n_components, self.dim
        strata = np.stack([rng.permutation(k) for _ in range(d)], axis=1)
        unit = (strata + rng.uniform(0.0, 1.0, size=(k, d))) / k
        means = low + unit * (high - low)
        std = np.maximum((high - low) / (2.0 * k ** (1.0 / d)), self.min_std)
        covariances = np.tile(np.diag(std**2), (k, 1, 1))
        return GaussianMixture(
            weights=np.full(k, 1.0 / k), means=means, covariances=covariances
        )

    # ------------------------------------------------------------------ solve
    def _clip(self, w: np.ndarray) -> np.ndarray:
        """Project natural parameters into the box and the std bounds."""
        layout, k, d = self._layout, self.n_components, self.dim
        w = w.copy()
        if self.bounds is not None:
            low, high = self.bounds
            w[layout.means] = np.clip(w[layout.means], np.tile(low, k), np.tile(high, k))
        chol = w[layout.chol].reshape(k, layout.tri)
        chol[:, :d] = np.clip(chol[:, :d], self._log_std_lb, self._log_std_ub)
        w[layout.chol] = chol.reshape(-1)
        return w

    def _natural_bounds(self, logits0: np.ndarray, freeze: bool) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the natural parameters ``w`` for one solve."""
        layout, k, d = self._layout, self.n_components, self.dim
        lbx = np.full(layout.n_w, -np.inf)
        ubx = np.full(layout.n_w, np.inf)
        if self.bounds is not None:
            lbx[layout.means] = np.tile(self.bounds[0], k)
            ubx[layout.means] = np.tile(self.bounds[1], k)
        chol_lb = np.full((k, layout.tri), -np.inf)
        chol_ub = np.full((k, layout.tri), np.inf)
        chol_lb[:, :d] = self._log_std_lb
        chol_ub[:, :d] = self._log_std_ub
        lbx[layout.chol] = chol_lb.reshape(-1)
        ubx[layout.chol] = chol_ub.reshape(-1)
        sl = layout.logits
        if freeze:
            lbx[sl] = ubx[sl] = logits0
        else:
            # Softmax is shift-invariant: pin the largest logit, bound the rest.
            ref = int(np.argmax(logits0))
            top = logits0[ref]
            lbx[sl], ubx[sl] = top - _LOGIT_RANGE, top + _LOGIT_RANGE
            lbx[sl.start + ref] = ubx[sl.start + ref] = top
        return lbx, ubx

    def _solve_phase(
        self, w0: np.ndarray, p: np.ndarray, kl0: float, freeze: bool
    ) -> tuple[np.ndarray, float, int, str]:
        """One IPOPT solve from ``w0``; returns ``(w, kl, iterations, status)``.

        Keeps the start point if the solve ends above it.
        """
        lbx, ubx = self._natural_bounds(w0[self._layout.logits], freeze)
        phase = "frozen" if freeze else "free"
        if self._solver is None:
            w, iters, status = self._lbfgsb(w0, p, lbx, ubx, phase)
        else:
            sol = self._solver(x0=w0, p=p, lbx=lbx, ubx=ubx)
            stats = self._solver.stats()
            status = str(stats.get("return_status", "unknown"))
            iters = int(stats.get("iter_count", 0))
            if status not in ACCEPTABLE_STATUSES:
                raise SolverError(
                    f"IPOPT failed in the {phase}-weights phase "
                    f"with status '{status}' after {iters} iterations"
                )
            w = np.asarray(sol["x"]).reshape(-1)
        # Re-evaluate at the projected point so that ``kl`` is exactly the
        # objective of the returned mixture.
        w = self._clip(w)
        kl = float(self._kl_fn(w, p))
        if not math.isfinite(kl):
            raise SolverError(
                f"the objective is not finite at IPOPT's solution (status '{status}')"
            )
        if kl > kl0:
            return w0, kl0, iters, status
        return w, kl, iters, status

    def _lbfgsb(
        self, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, phase: str
    ) -> tuple[np.ndarray, int, str]:
        """scipy L-BFGS-B from ``w0`` within ``[lbx, ubx]``; returns ``(w, iterations, status)``.

        Every termination (converged, iteration limit, a line search that
        cannot progress) is accepted — the caller keeps the better of start
        and end; a non-finite objective or gradient raises :class:`SolverError`.
        """
        p_dm = ca.DM(p)

        def fun_and_grad(w: np.ndarray) -> tuple[float, np.ndarray]:
            f, g = self._fg(w, p_dm)
            f, g = float(f), np.asarray(g, dtype=float).ravel()
            if not (math.isfinite(f) and np.all(np.isfinite(g))):
                raise SolverError(
                    f"L-BFGS-B, {phase}-weights phase: the objective or its gradient is not finite "
                    f"at an iterate (value {f})"
                )
            return f, g

        res = minimize(
            fun_and_grad, w0, jac=True, method="L-BFGS-B", bounds=Bounds(lbx, ubx),
            options={"maxiter": self.max_iter, "maxcor": 20, "gtol": self.tol, "ftol": 1e-12},
        )
        return np.asarray(res.x, dtype=float), int(res.nit), f"L-BFGS-B: {res.message}"

    def fit(self, p_value: np.ndarray, init: GaussianMixture | None = None) -> QFitResult:
        """Fit q to ``p̃(·; p_value)``.

        Args:
            p_value: The target's parameters, shape ``(n_params,)``.
            init: Starting mixture (warm start: the previous result's ``q``).
                Its weights are the frozen weights of phase 1. When ``None``,
                :meth:`init_from_bounds` on ``bounds`` with ``seed``.

        Returns:
            The fit; see :class:`QFitResult`.

        Raises:
            InvalidInputError: Bad ``p_value`` or ``init``, or neither ``init``
                nor ``bounds``.
            SolverError: IPOPT ended with a status outside
                :data:`ACCEPTABLE_STATUSES` or a non-finite objective.
        """
        t0 = time.perf_counter()
        p = self._check_p(p_value)
        if init is None:
            if self.bounds is None:
                raise InvalidInputError("fit needs init when the fitter has no bounds")
            init = self.init_from_bounds(*self.bounds, np.random.default_rng(self.seed))
        w = self._layout.pack(self._check_init(init))
        w = self._clip(w)
        kl = float(self._kl_fn(w, p))
        if not math.isfinite(kl):
            raise InvalidInputError(
                f"the objective is not finite at init ({kl}); is log_target finite there?"
            )
        history = [kl]
        iterations = 0
        statuses = []
        phases = [True, False] if self.free_weights else [True]
        for freeze in phases:
            w, kl, iters, status = self._solve_phase(w, p, kl, freeze)
            history.append(kl)
            iterations += iters
            statuses.append(status)
        q = self._layout.mixture(w)
        return QFitResult(
            q=q,
            kl=kl,
            kl_history=tuple(history),
            entropy=float(renyi2(q)),
            iterations=iterations,
            status="; ".join(statuses),
            seconds=time.perf_counter() - t0,
        )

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
:func:`~planner.qfit.draws.moment_matched_draws`: with raw draws the fit stretches q along the
directions the draws under-sample; standardised, a Gaussian target is
recovered exactly.

The estimate is deterministic and smooth in (μ, L, logits), so IPOPT (or
L-BFGS-B) solves it. Its value and gradient are the closed form of
:class:`~planner.qfit.mixture_kl.MixtureKL` on the target's values and gradients at the
draws, in both modes. The exact mode's IPOPT NLP (numpy callbacks,
:mod:`~planner.qfit.callbacks`) is built once per :class:`ReverseKLFit` and reused by
every :meth:`ReverseKLFit.fit`, which sets the target's parameters ``p`` first (warm
start: pass the previous ``q`` as ``init``). Each fit has two phases: (1) weights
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
  (:func:`~planner.qfit.objective.surrogate_hessian`: the target's D×D Hessian per draw —
  the planner's :meth:`~planner.target.Target.value_gradient_hessian`, the information
  density's by the complex step on its closed-form gradient — then a cheap quadratic
  surrogate differentiated in the mixture parameters by CasADi). It replaced the expanded SX
  graph of the whole objective and its Hessian (same values, gradients and Hessians to 1e-14,
  the same iterates; reach2d q fit 2.1 s → 0.75 s, see README).
  A solve ending with one of :data:`ACCEPTABLE_STATUSES`
  (``Solve_Succeeded``, ``Solved_To_Acceptable_Level``,
  ``Maximum_Iterations_Exceeded``, ``Search_Direction_Becomes_Too_Small``)
  is accepted; any other status (``Invalid_Number_Detected``, restoration
  failure, ...) raises :class:`~models.errors.SolverError` naming it.
* ``"limited-memory"``: scipy's L-BFGS-B on the objective and its gradient,
  both in closed form (:class:`~planner.qfit.mixture_kl.MixtureKL`, numpy, batched over
  the draws and components) on the target's values and gradients at the draws (the
  planner's :meth:`~planner.target.Target.value_and_gradient`: the information density's
  own numpy closed form, CasADi's for the other terms). It replaced one CasADi graph of the
  whole objective and its reverse-mode gradient (same values and gradients to 1e-14, the
  same iterates; Panda fit 3.34 s → 1.61 s and construction 6.4 s → 0.5 s on the shared
  machine, medians of 5). Every termination is accepted (converged,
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
Modules: :mod:`~planner.qfit.layout` (the decision vector and its bounds),
:mod:`~planner.qfit.draws` (the fixed standardised draws),
:mod:`~planner.qfit.objective` (the fixed-draw KL's mixture terms as a CasADi graph and the chain-rule Hessian),
:mod:`~planner.qfit.mixture_kl` (the fixed-draw KL and its gradient in closed form, for both modes),
:mod:`~planner.qfit.callbacks` (the exact mode's IPOPT functions as CasADi callbacks on numpy),
:mod:`~planner.qfit.checks` (validation of the arguments),
:mod:`~planner.qfit.solvers` (one IPOPT or L-BFGS-B phase),
:mod:`~planner.qfit.result` (:class:`QFitResult`) and :mod:`~planner.qfit.fit`
(:class:`ReverseKLFit`: build once, solve per fit).
"""

from .fit import AUTO_EXACT_MAX_DIM, DEFAULT_MAX_ITER, ReverseKLFit
from .result import QFitResult
from .solvers import ACCEPTABLE_STATUSES

__all__ = [
    "ACCEPTABLE_STATUSES",
    "AUTO_EXACT_MAX_DIM",
    "DEFAULT_MAX_ITER",
    "QFitResult",
    "ReverseKLFit",
]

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
:mod:`planner.nlp_callbacks`) is built once per :class:`ReverseKLFit` and reused by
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
  the same iterates; reach2d q fit 2.43 s → 0.59 s, see README).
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

Measured (README, "One query", session 9; idle 2-core machine):

* reach2d (K = 6, N = 8, 20 policy components of which 7 in use): exact, 82 iterations,
  0.59 s cold (the expanded SX graph of the objective and its Hessian it replaced: 2.43 s for
  the same iterates). L-BFGS-B ends in a worse local optimum there (KL 1.86 against 1.61)
  but in a better one on the synthetic 2-D target of ``bench/bench_qfit.py`` (0.44 against
  1.17): which local optimum each reaches depends on the target; exact Newton converges in
  fewer, costlier iterations.
* Panda (D = 7, K = 10, N = 8, 40 policy components): 30 + 30 L-BFGS-B iterations in
  0.66 s (1.56 s before the information density dropped its padding components). The exact
  Hessian would cost a D × D Hessian per draw through the feature map. Hence the budget
  :data:`DEFAULT_MAX_ITER` and warm starts (the optimisation continues across
  active-learning iterations).

``hessian="auto"`` uses the exact Hessian up to :data:`AUTO_EXACT_MAX_DIM`
dimensions (and when the target has second derivatives) and L-BFGS-B above.
Modules: :mod:`~planner.qfit.layout` (the decision vector and its bounds),
:mod:`~planner.qfit.draws` (the fixed standardised draws),
:mod:`~planner.qfit.objective` (the fixed-draw KL's mixture terms as a CasADi graph and the chain-rule Hessian;
the exact mode's IPOPT functions are callbacks of :mod:`planner.nlp_callbacks`),
:mod:`~planner.qfit.mixture_kl` (the fixed-draw KL and its gradient in closed form, for both modes),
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

"""The reverse-KL fit of ``q(x)``: the NLP built once, solved in two phases per fit (see :mod:`planner.qfit`)."""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import casadi as ca
import numpy as np

from models.entropy import renyi2
from models.errors import InvalidInputError, SolverError
from models.mixtures import GaussianMixture

from .checks import check_box, check_init, check_p, validate_batch, validate_target
from .draws import box_spread_mixture, moment_matched_draws
from .layout import LOGIT_RANGE, Layout
from .mixture_kl import MixtureKL
from ..nlp_callbacks import HessianCallback, ObjectiveCallback, Parameters
from .objective import mixture_terms, point_fgh, surrogate_hessian
from .result import QFitResult
from .solvers import ipopt_phase, lbfgsb_phase

__all__ = ["AUTO_EXACT_MAX_DIM", "DEFAULT_MAX_ITER", "ReverseKLFit"]

#: Iterations per phase when ``max_iter=None``. Exact-Hessian (IPOPT) solves
#: converge well within the limit; L-BFGS-B ones are budgeted (about 13 ms
#: per iteration for the 7-D Panda target, see the module docstring).
DEFAULT_MAX_ITER: dict[str, int] = {"exact": 200, "limited-memory": 30}

#: ``hessian="auto"`` uses the exact Hessian for ``dim <= AUTO_EXACT_MAX_DIM``.
AUTO_EXACT_MAX_DIM: int = 4


class ReverseKLFit:
    """Reverse-KL Gaussian-mixture fit of an unnormalised log target (math.md §7).

    The objective above (variables ``w = [μ, chol, logits]``, parameter ``p``) is
    evaluated in closed form on the target at the draws; for the exact Hessian its
    IPOPT solver (numpy callbacks, :mod:`planner.nlp_callbacks`) is built once here;
    :meth:`fit` only solves.

    Args:
        log_target: ``f(x (dim,), p (n_params,)) -> log p̃(x; p)`` (scalar), or
            ``f(x) -> scalar`` when there are no parameters. Unless the numpy
            callables below are given, its values, gradients (and, for the exact
            Hessian, second derivatives) at the K·N draws come from it mapped over
            them (a ``casadi.Callback`` inside works too, with its own derivatives
            or finite differences; it has no second derivatives, so "auto" then
            falls back to the limited-memory fit).
        dim: Dimension D of ``x``.
        n_components: Number K of mixture components (≥ 1).
        n_draws: Number N of fixed draws per component (≥ 1; ``N > D`` for
            the standardisation of :func:`~planner.qfit.draws.moment_matched_draws`).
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
            target at every column (e.g. :meth:`planner.target.Target.batch_function`):
            when ``target_value_and_gradient`` is not given, the values and gradients
            at the draws come from it (one vectorised MX graph instead of K·N copies
            of the point function).
        target_value_and_gradient: Optional ``(X (dim, K·N), p) -> (f (K·N,), ∇_x f (dim, K·N))``
            in numpy (e.g. :meth:`planner.target.Target.value_and_gradient`). Both modes
            evaluate their objective and gradient as the closed form of
            :class:`~planner.qfit.mixture_kl.MixtureKL` on these.
        target_value_gradient_hessian: Optional ``(X, p) -> (f, ∇_x f, ∇²_x f (dim, dim, K·N))``
            in numpy (e.g. :meth:`planner.target.Target.value_gradient_hessian`): the
            exact mode's Hessian is the chain rule
            (:func:`~planner.qfit.objective.surrogate_hessian`) on these; when ``None``,
            on CasADi's Hessian of ``log_target`` at each draw.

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
        target_value_and_gradient: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
        target_value_gradient_hessian: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
        | None = None,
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
        self.n_params = validate_target(log_target, self.dim, n_params)
        self._batch = validate_batch(batch_log_target, self.dim, self.n_components * self.n_draws, self.n_params)
        if target_value_and_gradient is not None and not callable(target_value_and_gradient):
            raise InvalidInputError("target_value_and_gradient must be a callable (X, p) -> (values, gradients)")
        self._target_fg = target_value_and_gradient
        if target_value_gradient_hessian is not None and not callable(target_value_gradient_hessian):
            raise InvalidInputError("target_value_gradient_hessian must be a callable (X, p) -> (values, gradients, Hessians)")
        self._target_fgh = target_value_gradient_hessian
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
        self.bounds = check_box(bounds, "bounds", self.dim) if bounds is not None else None

        self._layout = Layout(self.dim, self.n_components)
        rng = np.random.default_rng(self.seed)
        #: Fixed draws ε, shape (K, D, N).
        self._eps = moment_matched_draws(rng, self.n_components, self.dim, self.n_draws)
        self._mixture_kl = MixtureKL(self._layout, self._eps)
        self._build(log_target)
        self.construction_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self, log_target: ca.Function) -> None:
        """The objective in closed form on the target at the draws; for the exact mode also IPOPT's NLP."""
        self._set_std_bounds()
        self._target_fg = self._target_fg or self._casadi_target_fg(log_target)
        self._fg = self._closed_form_fg
        self._solver = None
        self.chain_rule_hessian = False
        if self.hessian != "exact":
            return
        n_points = self.n_components * self.n_draws
        fgh = self._target_fgh
        if fgh is None:
            try:
                fgh = self._casadi_target_fgh(point_fgh(log_target, self.dim, self.n_params, n_points))
            except RuntimeError as exc:  # no second derivatives, e.g. a Callback inside
                if not self._auto_hessian:
                    raise InvalidInputError(
                        "hessian='exact' needs the second derivatives of log_target, which CasADi "
                        f"cannot form ({str(exc).splitlines()[0]}); use hessian='limited-memory'"
                    ) from exc
                self.hessian = "limited-memory"
                if not self._max_iter_given:
                    self.max_iter = DEFAULT_MAX_ITER["limited-memory"]
                return
        self.chain_rule_hessian = True
        layout = self._layout
        surrogate = surrogate_hessian(mixture_terms(layout, self._eps), layout, n_points)
        self._params = Parameters(self.n_params)
        points = self._mixture_kl.points

        def hessian(w: np.ndarray, p: np.ndarray) -> ca.DM:
            X = points(w)
            f, g, h = fgh(X, p)
            d, n = X.shape
            return surrogate(w, X, np.reshape(f, (1, n)), g, np.reshape(h, (d * d, n), order="F"))

        # The callbacks must outlive the solver (CasADi holds no Python reference to them).
        self._objective_cb = ObjectiveCallback(self._fg, layout.n_w, self._params, "qfit_kl")
        self._hessian_cb = HessianCallback(hessian, layout.n_w, self._params, surrogate.sparsity_out(0), "qfit_hess")
        ws = ca.MX.sym("w", layout.n_w)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
        hess_lag = ca.Function("qfit_hess_lag", [ws, ca.MX.sym("p", 0), lam_f, lam_g], [lam_f * self._hessian_cb(ws)],
                               ["x", "p", "lam_f", "lam_g"], ["hess"])
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            "ipopt.max_iter": self.max_iter,
            "hess_lag": hess_lag,
        }
        self._solver = ca.nlpsol("qfit", "ipopt", {"x": ws, "f": self._objective_cb(ws)}, opts)

    def _casadi_target_fg(self, log_target: ca.Function) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """``(X, p) -> (f, ∇f)`` at the draws by CasADi: ``batch_log_target`` if given, else ``log_target`` mapped."""
        k, n = self.n_components, self.n_draws
        xs = ca.MX.sym("X", self.dim, k * n)
        pm = ca.MX.sym("p", self.n_params)
        if self._batch is not None:
            row = self._batch(xs, pm)
        else:
            fmap = log_target.map(k * n)
            row = fmap(xs, pm) if log_target.n_in() == 2 else fmap(xs)
        fg = ca.Function("qfit_target_fg", [xs, pm], [row, ca.gradient(ca.sum2(row), xs)])

        def target_fg(X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            f, g = fg(X, p)
            return np.asarray(f, dtype=float).reshape(-1), np.asarray(g, dtype=float)

        return target_fg

    def _casadi_target_fgh(self, fgh: ca.Function) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]]:
        """``(X, p) -> (f (n,), ∇f (D, n), ∇²f (D, D, n))`` in numpy from :func:`point_fgh`'s map."""
        d = self.dim

        def target_fgh(X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, ...]:
            f, g, h = fgh(X, p)
            n = X.shape[1]
            return (np.asarray(f, dtype=float).reshape(-1), np.asarray(g, dtype=float),
                    np.asarray(h, dtype=float).reshape(d, d, n, order="F"))

        return target_fgh

    def _set_std_bounds(self) -> None:
        """Bounds on the log-diagonal of every Cholesky factor."""
        self._log_std_lb = math.log(self.min_std)
        self._log_std_ub = (
            math.log(float(np.max(self.bounds[1] - self.bounds[0])))
            if self.bounds is not None
            else math.inf
        )

    def _closed_form_fg(self, w: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """``(KL(w), ∇_w KL)``: :class:`~planner.qfit.mixture_kl.MixtureKL` on the target at the draws."""
        f, g = self._target_fg(self._mixture_kl.points(w), p)
        return self._mixture_kl.value_and_gradient(w, f, g)

    def _kl(self, w: np.ndarray, p: np.ndarray) -> float:
        """The objective at ``w`` (the closed form, in either Hessian mode)."""
        f, _ = self._target_fg(self._mixture_kl.points(w), p)
        return self._mixture_kl.value(w, f)

    # ------------------------------------------------------------- utilities
    @property
    def draws(self) -> np.ndarray:
        """The fixed draws ε (standardised per component), shape ``(K, N, D)`` (a copy)."""
        return np.transpose(self._eps, (0, 2, 1)).copy()

    def kl_estimate(self, q: GaussianMixture, p_value: np.ndarray) -> float:
        """The objective ``Σ_m π_m (1/N) Σ_n [log q(x_mn) - f(x_mn, p)]`` at ``q``.

        ``x_mn = μ_m + chol(Σ_m) ε_mn`` with the fixed draws :attr:`draws`.
        """
        w = self._layout.pack(check_init(q, self.n_components, self.dim))
        return self._kl(w, check_p(p_value, self.n_params))

    def init_from_bounds(
        self, low: np.ndarray, high: np.ndarray, rng: np.random.Generator
    ) -> GaussianMixture:
        """K equal-weight components spread over the box ``[low, high]`` (:func:`~planner.qfit.draws.box_spread_mixture`)."""
        low, high = check_box((low, high), "init box", self.dim)
        return box_spread_mixture(low, high, self.n_components, self.min_std, rng)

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
            lbx[sl], ubx[sl] = top - LOGIT_RANGE, top + LOGIT_RANGE
            lbx[sl.start + ref] = ubx[sl.start + ref] = top
        return lbx, ubx

    def _solve_phase(
        self, w0: np.ndarray, p: np.ndarray, kl0: float, freeze: bool
    ) -> tuple[np.ndarray, float, int, str]:
        """One solve (IPOPT or L-BFGS-B) from ``w0``; returns ``(w, kl, iterations, status)``.

        Keeps the start point if the solve ends above it.
        """
        lbx, ubx = self._natural_bounds(w0[self._layout.logits], freeze)
        phase = "frozen" if freeze else "free"
        if self._solver is None:
            w, iters, status = lbfgsb_phase(self._fg, w0, p, lbx, ubx, phase, self.max_iter, self.tol)
        else:
            self._params.set(p)
            w, iters, status = ipopt_phase(self._solver, w0, lbx, ubx, phase)
        # Re-evaluate at the projected point so that ``kl`` is exactly the
        # objective of the returned mixture.
        w = self._clip(w)
        kl = self._kl(w, p)
        if not math.isfinite(kl):
            raise SolverError(
                f"the objective is not finite at IPOPT's solution (status '{status}')"
            )
        if kl > kl0:
            return w0, kl0, iters, status
        return w, kl, iters, status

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
                :data:`~planner.qfit.solvers.ACCEPTABLE_STATUSES` or a non-finite objective.
        """
        t0 = time.perf_counter()
        p = check_p(p_value, self.n_params)
        if init is None:
            if self.bounds is None:
                raise InvalidInputError("fit needs init when the fitter has no bounds")
            init = self.init_from_bounds(*self.bounds, np.random.default_rng(self.seed))
        w = self._layout.pack(check_init(init, self.n_components, self.dim))
        w = self._clip(w)
        kl = self._kl(w, p)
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

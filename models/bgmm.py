"""The BGMM control policy: a Bayesian GMM on ``[x, u]`` and its Student-t predictive.

Math (math.md §1): the variational posterior of scikit-learn's
``BayesianGaussianMixture`` (covariance_type="full") gives the predictive
mixture of multivariate t's (Bishop, PRML eq. 10.81)::

    p(ξ | data) = Σ_k π_k St(ξ | m_k, S_k, ν'_k)
    π_k  = E[π_k] (sklearn ``weights_``),  ν'_k = ν_k + 1 - D
    S_k  = (1 + β_k) ν_k / ((ν_k + 1 - D) β_k) · covariances_[k]

(sklearn stores ``W_k⁻¹ / ν_k`` as ``covariances_``).
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import BayesianGaussianMixture
from threadpoolctl import threadpool_limits

from ._validation import as_2d
from .conditioning import ConditionalTMixture, TMixtureConditioner
from .errors import InvalidInputError, NotFittedError
from .mixtures import StudentTMixture
from .posterior import VariationalPosterior

__all__ = ["BGMMPolicy", "predictive_from_sklearn"]

#: Refits with ``reg_covar`` ×100 each (and, without a given ``covariance_prior``, the data covariance
#: + ``reg_covar``·I as the Wishart scale) when sklearn reports collapsed components.
_REG_RETRIES = 2


def predictive_from_sklearn(bgmm: BayesianGaussianMixture, prune_dof: float = 0.5) -> tuple[StudentTMixture, np.ndarray]:
    """The Student-t predictive mixture of a fitted ``BayesianGaussianMixture``.

    Components whose Wishart dof grew by less than ``prune_dof`` over the prior
    (``ν_k - ν_0 < prune_dof``: almost no responsibility) are dropped and the
    remaining weights renormalised.

    Returns:
        ``(mixture, kept)`` with ``kept`` the indices of the kept components.
    """
    if getattr(bgmm, "covariance_type", None) != "full":
        raise InvalidInputError("predictive_from_sklearn needs covariance_type='full'")
    d = bgmm.means_.shape[1]
    nu = bgmm.degrees_of_freedom_
    kept = np.flatnonzero(nu - bgmm.degrees_of_freedom_prior_ >= prune_dof)
    if kept.size == 0:
        raise InvalidInputError("every BGMM component is empty; is the data degenerate?")
    beta = bgmm.mean_precision_[kept]
    nu_k = nu[kept]
    dof = nu_k + 1.0 - d
    factor = (1.0 + beta) * nu_k / (dof * beta)
    scales = factor[:, None, None] * bgmm.covariances_[kept]
    scales = 0.5 * (scales + np.swapaxes(scales, 1, 2))
    w = bgmm.weights_[kept]
    return StudentTMixture(w / w.sum(), bgmm.means_[kept], scales, dof), kept


class BGMMPolicy:
    """``p(u | x)`` from a Bayesian Gaussian mixture on joint state-action data.

    Args:
        n_components: upper bound on the number of mixture components.
        random_state: seed for scikit-learn's initialisation.
        weight_concentration_prior_type, weight_concentration_prior,
        mean_precision_prior, mean_prior, degrees_of_freedom_prior,
        covariance_prior, max_iter, n_init, tol, reg_covar, init_params:
            passed to ``sklearn.mixture.BayesianGaussianMixture``. The
            default ``degrees_of_freedom_prior`` is ``D + 1`` (sklearn's is
            ``D``) so that every kept component has a predictive dof above 2,
            which moment matching of the state marginal needs.
        prune_dof: see :func:`predictive_from_sklearn`.

    Fitted attributes: ``bgmm_`` (the sklearn model), ``predictive_`` (the
    joint :class:`StudentTMixture`), ``kept_components_``, ``n_states_``,
    ``n_actions_``, ``n_samples_``.
    """

    def __init__(
        self,
        n_components: int = 10,
        *,
        random_state=None,
        weight_concentration_prior_type: str = "dirichlet_process",
        weight_concentration_prior: float | None = None,
        mean_precision_prior: float | None = None,
        mean_prior=None,
        degrees_of_freedom_prior: float | None = None,
        covariance_prior=None,
        max_iter: int = 500,
        n_init: int = 1,
        tol: float = 1e-3,
        reg_covar: float = 1e-6,
        init_params: str = "kmeans",
        prune_dof: float = 0.5,
    ):
        self.n_components = n_components
        self.random_state = random_state
        self.weight_concentration_prior_type = weight_concentration_prior_type
        self.weight_concentration_prior = weight_concentration_prior
        self.mean_precision_prior = mean_precision_prior
        self.mean_prior = mean_prior
        self.degrees_of_freedom_prior = degrees_of_freedom_prior
        self.covariance_prior = covariance_prior
        self.max_iter = max_iter
        self.n_init = n_init
        self.tol = tol
        self.reg_covar = reg_covar
        self.init_params = init_params
        self.prune_dof = prune_dof

    def get_params(self, deep: bool = True) -> dict:
        """The constructor arguments (scikit-learn convention)."""
        return {name: getattr(self, name) for name in inspect.signature(type(self).__init__).parameters if name != "self"}

    def __repr__(self) -> str:
        fitted = f", fitted with {self.predictive_.n_components} components" if hasattr(self, "predictive_") else ""
        return f"BGMMPolicy(n_components={self.n_components}{fitted})"

    # -- fitting ------------------------------------------------------------------
    def fit(self, states, actions, init: "BGMMPolicy | VariationalPosterior | None" = None) -> "BGMMPolicy":
        """Fit on states ``(N, Dx)`` and actions ``(N, Du)``; returns ``self``.

        Args:
            init: a fitted :class:`BGMMPolicy`, or its :class:`~models.posterior.VariationalPosterior`,
                with the same ``n_components`` and state and action dimensions, whose variational posterior
                starts the EM iterations (scikit-learn's ``warm_start``), instead of k-means from
                ``random_state``: a refit on data that grew by one demonstration then starts from the
                last fit's partition (docs/math.md §10).
                The priors are the new data's, as in a fit from scratch.
        """
        X = as_2d(states, "states")
        U = as_2d(actions, "actions")
        if X.shape[0] != U.shape[0]:
            raise InvalidInputError(
                f"states and actions must have the same number of rows, got {X.shape[0]} and {U.shape[0]}"
            )
        if init is not None:
            if isinstance(init, BGMMPolicy):
                init = VariationalPosterior.of(init)
            if not isinstance(init, VariationalPosterior):
                raise InvalidInputError(f"init must be a fitted BGMMPolicy or a VariationalPosterior, got {init!r}")
            if (init.n_components, init.n_states, init.n_actions) != (self.n_components, X.shape[1], U.shape[1]):
                raise InvalidInputError(
                    f"init has {init.n_components} components on {init.n_states} states and {init.n_actions} "
                    f"actions; this fit has {self.n_components} on {X.shape[1]} and {U.shape[1]}")
        if not isinstance(self.n_components, (int, np.integer)) or self.n_components < 1:
            raise InvalidInputError(f"n_components must be a positive integer, got {self.n_components!r}")
        data = np.hstack([X, U])
        n, d = data.shape
        if n < max(self.n_components, 2):
            raise InvalidInputError(
                f"too few samples: {n} samples for n_components={self.n_components} (need at least {max(self.n_components, 2)})"
            )
        dof_prior = d + 1.0 if self.degrees_of_freedom_prior is None else self.degrees_of_freedom_prior
        reg = float(self.reg_covar)
        covariance_prior = self.covariance_prior
        for attempt in range(_REG_RETRIES + 1):
            try:
                bgmm = self._fit_sklearn(data, dof_prior, reg, covariance_prior, init)
                break
            except ValueError as exc:  # sklearn: "some components have ill-defined empirical covariance"
                if "ill-defined empirical covariance" not in str(exc):
                    raise
                if attempt == _REG_RETRIES:
                    raise InvalidInputError(
                        f"the BGMM fit failed with collapsed components even with reg_covar = {reg:g} "
                        f"({n} samples of dimension {d}; are the demonstrations degenerate?)") from None
                reg *= 100.0  # a collapsed (e.g. constant) demonstration: regularise the covariances more
                if self.covariance_prior is None:
                    # sklearn's default Wishart scale is the data's covariance, singular when the data lie
                    # on a subspace (one straight demonstration at constant speed); an almost empty
                    # component then keeps it as its covariance whatever reg_covar is
                    covariance_prior = np.atleast_2d(np.cov(data.T)) + reg * np.eye(d)
        self.reg_covar_used_ = reg
        self.bgmm_ = bgmm
        self.predictive_, self.kept_components_ = predictive_from_sklearn(bgmm, self.prune_dof)
        self.n_states_ = X.shape[1]
        self.n_actions_ = U.shape[1]
        self.n_samples_ = n
        self._conditioner = TMixtureConditioner(self.predictive_, self.n_states_)
        return self

    def _fit_sklearn(self, data: np.ndarray, dof_prior: float, reg_covar: float,
                     covariance_prior, init: "VariationalPosterior | None" = None) -> BayesianGaussianMixture:
        bgmm = BayesianGaussianMixture(
            n_components=self.n_components,
            covariance_type="full",
            weight_concentration_prior_type=self.weight_concentration_prior_type,
            weight_concentration_prior=self.weight_concentration_prior,
            mean_precision_prior=self.mean_precision_prior,
            mean_prior=self.mean_prior,
            degrees_of_freedom_prior=dof_prior,
            covariance_prior=covariance_prior,
            max_iter=self.max_iter,
            n_init=self.n_init,
            tol=self.tol,
            reg_covar=reg_covar,
            init_params=self.init_params,
            random_state=self.random_state,
        )
        if init is not None:  # start EM from init's variational posterior (sklearn skips its initialisation)
            init.set_on(bgmm)
            bgmm.warm_start = True
        # The matrices are tiny: BLAS threads only add contention (5x slower on 2 busy cores).
        with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
            warnings.simplefilter("ignore", ConvergenceWarning)
            bgmm.fit(data)
        return bgmm

    def _check_fitted(self) -> None:
        if not hasattr(self, "predictive_"):
            raise NotFittedError("this BGMMPolicy is not fitted yet: call fit(states, actions) first")

    @property
    def conditioner_(self) -> TMixtureConditioner:
        """The precomputed conditioning of :attr:`predictive_` on the state block."""
        self._check_fitted()
        return self._conditioner

    @property
    def state_marginal_(self) -> StudentTMixture:
        """``p(x)``: the predictive marginal over the states."""
        self._check_fitted()
        return self.predictive_.marginal(np.arange(self.n_states_))

    # -- the policy ------------------------------------------------------------------
    def condition(self, x) -> ConditionalTMixture:
        """``p(u | x)`` for one state ``(Dx,)`` or a batch ``(N, Dx)`` (math.md §2–3)."""
        self._check_fitted()
        return self._conditioner.condition(x)

    def predict(self, X) -> np.ndarray:
        """Mean actions ``E[u | x]``: ``(N, Du)`` for ``(N, Dx)`` (or ``(Du,)`` for ``(Dx,)``)."""
        return self.condition(X).mean()

    def sample(self, X, rng=None) -> np.ndarray:
        """One action drawn from ``p(u | x)`` per state."""
        return self.condition(X).sample(rng)

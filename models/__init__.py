"""Plain-numpy models: mixtures, the BGMM policy, its uncertainty, Rényi entropy, products of experts."""

from .bgmm import BGMMPolicy, predictive_from_sklearn
from .conditioning import EPISTEMIC_JITTER, ConditionalTMixture, TMixtureConditioner
from .entropy import renyi2, renyi2_pairwise
from .errors import (
    ActiveBGMMError,
    InfeasibleError,
    InvalidInputError,
    MissingDependencyError,
    NotFittedError,
    SolverError,
)
from .covariances import PairwiseEigen, ScaledCovariances
from .mixtures import GaussianMixture, StudentTMixture
from .poe import CalibratedTracker, LinearTracker, ProductOfExperts
from .posterior import VariationalPosterior

__all__ = [
    "BGMMPolicy",
    "predictive_from_sklearn",
    "ConditionalTMixture",
    "TMixtureConditioner",
    "EPISTEMIC_JITTER",
    "renyi2",
    "renyi2_pairwise",
    "GaussianMixture",
    "StudentTMixture",
    "ScaledCovariances",
    "PairwiseEigen",
    "LinearTracker",
    "CalibratedTracker",
    "ProductOfExperts",
    "VariationalPosterior",
    "ActiveBGMMError",
    "InvalidInputError",
    "NotFittedError",
    "InfeasibleError",
    "SolverError",
    "MissingDependencyError",
]

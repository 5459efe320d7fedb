"""Terms of the unnormalised log target ``log p̃(x)``: one concept per file."""

from .base import Term
from .expression import ExpressionTerm
from .failure_share import FailureShare
from .failure_visits import FailureVisitDensity, arc_length_resample
from .information_density import InformationDensity
from .joint_limits import JointLimits, log_ndtr
from .mapped import MappedTerm
from .novelty import Novelty, grid_thin
from .region_prior import RegionPrior
from .upright import UprightPrior

__all__ = ["Term", "ExpressionTerm", "FailureShare", "FailureVisitDensity", "InformationDensity", "JointLimits", "MappedTerm", "Novelty",
           "RegionPrior", "UprightPrior", "arc_length_resample", "grid_thin", "log_ndtr"]

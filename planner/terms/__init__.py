"""Terms of the unnormalised log target ``log p̃(x)``: one concept per file."""

from .base import Term
from .expression import ExpressionTerm
from .information_density import InformationDensity
from .joint_limits import JointLimits, log_ndtr
from .mapped import MappedTerm
from .region_prior import RegionPrior
from .upright import UprightPrior

__all__ = ["Term", "ExpressionTerm", "InformationDensity", "JointLimits", "MappedTerm", "RegionPrior", "UprightPrior", "log_ndtr"]

"""Feasibility constraints of the query NLP: one concept per file."""

from .base import Constraint, ConstraintRows
from .expression import ExpressionConstraint
from .numeric import NumericCallback, NumericConstraint
from .rectangles import BoxClearance, smooth_box_distance

__all__ = [
    "Constraint",
    "ConstraintRows",
    "ExpressionConstraint",
    "NumericCallback",
    "NumericConstraint",
    "BoxClearance",
    "smooth_box_distance",
]

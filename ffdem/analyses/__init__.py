"""Analyses: the static solve, its result and the treatment of supports."""

from .limit import LimitInfeasibleError, LimitResult, limit_analysis
from .monitor import Monitor
from .result import Result
from .safety import SafetyResult, factor_of_safety
from .static import solve
from .supports import plan_supports, remove_mean_rigid_motion, rigid_modes

__all__ = [
    "LimitInfeasibleError",
    "LimitResult",
    "Result",
    "Monitor",
    "SafetyResult",
    "factor_of_safety",
    "limit_analysis",
    "plan_supports",
    "remove_mean_rigid_motion",
    "rigid_modes",
    "solve",
]

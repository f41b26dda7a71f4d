"""ffdem: the face-to-face distinct element method as a quasi-static implicit solver.

Rigid blocks with 6 DOF are joined by distributed normal and shear springs over
their shared faces (Guo & Li 2002, after Dowding et al. 1983). The static
answer comes from one sparse solve (elastic joints) instead of dynamic relaxation.
"""

from . import analytic, kinds, masonry, plot
from .analyses import (
    LimitResult,
    Monitor,
    Result,
    SafetyResult,
    factor_of_safety,
    limit_analysis,
    solve,
)
from .errors import AccuracyWarning, ConvergenceError, InputError, MechanismError, SolverError
from .geometry import BlockSystem, JointSet, box_grid, cut_blocks, from_meshio, from_polyhedra
from .io import write_pvd, write_pvtu, write_vtu
from .laws import Elastic, MohrCoulomb, NoTension
from .model import Model

__version__ = "0.1.0"

__all__ = [
    "AccuracyWarning",
    "BlockSystem",
    "ConvergenceError",
    "Elastic",
    "InputError",
    "JointSet",
    "LimitResult",
    "MechanismError",
    "Model",
    "MohrCoulomb",
    "NoTension",
    "Result",
    "Monitor",
    "SafetyResult",
    "SolverError",
    "analytic",
    "box_grid",
    "cut_blocks",
    "factor_of_safety",
    "kinds",
    "from_meshio",
    "from_polyhedra",
    "limit_analysis",
    "masonry",
    "plot",
    "solve",
    "write_pvd",
    "write_pvtu",
    "write_vtu",
]

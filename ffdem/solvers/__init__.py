"""Linear solvers behind one interface (:class:`LinearSolver`)."""

from .amg import AMGSolver
from .base import LinearSolver
from .blas import system_blas_kind
from .direct import HAVE_CHOLMOD, CholmodSolver, ScipyDirectSolver, direct_solver

__all__ = [
    "AMGSolver",
    "HAVE_CHOLMOD",
    "CholmodSolver",
    "LinearSolver",
    "ScipyDirectSolver",
    "direct_solver",
    "system_blas_kind",
]

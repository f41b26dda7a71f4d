"""Linear solvers behind one interface (:class:`LinearSolver`)."""

from .base import LinearSolver
from .blas import system_blas_kind
from .direct import HAVE_CHOLMOD, CholmodSolver, ScipyDirectSolver, direct_solver

__all__ = [
    "HAVE_CHOLMOD",
    "CholmodSolver",
    "LinearSolver",
    "ScipyDirectSolver",
    "direct_solver",
    "system_blas_kind",
]

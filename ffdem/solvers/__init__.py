"""Linear solvers behind one interface (:class:`LinearSolver`), and their registry."""

from .amg import AMGSolver
from .base import LinearSolver
from .blas import system_blas_kind
from .direct import HAVE_CHOLMOD, CholmodSolver, ScipyDirectSolver, direct_solver
from .registry import AMGOptions, DirectOptions, PetscOptions, SolverSpec, parse_method, register

__all__ = [
    "AMGOptions",
    "AMGSolver",
    "DirectOptions",
    "PetscOptions",
    "SolverSpec",
    "parse_method",
    "register",
    "HAVE_CHOLMOD",
    "CholmodSolver",
    "LinearSolver",
    "ScipyDirectSolver",
    "direct_solver",
    "system_blas_kind",
]

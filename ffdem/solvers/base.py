"""The linear-solver interface shared by the direct, AMG and PETSc back ends.

A solver is a small object: :meth:`LinearSolver.factorize` takes a symmetric
positive definite matrix (scalar CSR, whose structure may be shared between
calls so that symbolic work can be reused), :meth:`LinearSolver.solve` returns
``A⁻¹ b``. ``info`` collects what the back end wants to report (ordering,
fill, iterations).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


class LinearSolver(ABC):
    """Solve ``A x = b`` for a symmetric positive definite sparse A."""

    #: Short name used in logs and results.
    name: str = "linear"
    #: True when the solver takes the block-reduced matrix (6 × 6 blocks kept,
    #: identity rows on constrained DOFs) and uses the rigid-body near-null space.
    block_rows: bool = False

    def __init__(self) -> None:
        self.info: dict[str, Any] = {}

    @abstractmethod
    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Prepare to solve with A (factorise, or build a preconditioner).

        ``near_nullspace`` (n, k) carries the rigid-body modes of the rows, for
        back ends that use them (AMG, PETSc GAMG); direct solvers ignore it.
        """

    @abstractmethod
    def solve(self, b: np.ndarray) -> np.ndarray:
        """``A⁻¹ b`` for the last matrix given to :meth:`factorize`; b is (n,) or (n, k)."""

    def solve_to(self, b: np.ndarray, rtol: float) -> np.ndarray:
        """``A⁻¹ b`` to relative residual ``rtol`` where the back end is iterative.

        A Newton solve passes its forcing term here
        (:func:`ffdem.solvers.krylov.forcing_term`); a direct factor solves
        exactly and ignores ``rtol`` (this default).
        """
        return self.solve(b)

    def known_residual(self, x: np.ndarray) -> tuple[float, float] | None:
        """``(‖b − A x‖ / ‖b‖, residual floor)`` of the last solve, if it returned ``x``.

        An iterative solver checks its true residual and the floor
        ``ε‖|A||x|‖ / ‖b‖`` (:mod:`ffdem.solvers.accuracy`) before it returns;
        this hands those two numbers to the caller's check so that it does
        not form ``A x`` and ``|A||x|`` again. ``None`` (the default) when the
        solver did not compute them or ``x`` is not the array its last
        solve returned.
        """
        return None

    def release(self) -> None:
        """Free the numbers of the last :meth:`factorize`, keeping what a refactorisation reuses.

        ``ffdem.solve`` calls it on the solvers it made itself once the
        solution is in hand, before the post-processing, so that the
        preconditioner's memory is not held beside the stress recovery. This
        default keeps everything (a direct factor's symbolic analysis and its
        numbers live in one object, and :meth:`solve` still works); AMG drops
        its hierarchy and matrix and keeps its aggregates, so that its
        :meth:`solve` needs a new :meth:`factorize`.
        """
        return None

    def preconditioner(self, n: int) -> spla.LinearOperator:
        """An approximate inverse (n × n) of the factorised matrix, for a Krylov method.

        The default is the solve itself (exact for a direct factor); AMG
        overrides it with one V-cycle.
        """
        return spla.LinearOperator((n, n), matvec=self.solve)

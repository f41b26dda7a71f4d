"""Smoothed-aggregation AMG for deformable-block models (12 × 12 block rows).

:class:`~ffdem.solvers.amg.AMGSolver` takes block rows of any size: a BSR
matrix whose blocks are not 6 × 6 gets the same stiffness-graph aggregates
and the rigid-body near-nullspace (:meth:`AMGSolver._factorize_blocks`). This
class is that solver with 12 × 12 blocks forced on its input, kept for code
that names it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .amg import AMGSolver

#: DOFs per block row.
BLOCK = 12


class DeformableAMGSolver(AMGSolver):
    """AMG-CG for matrices of 12 × 12 block rows (constant-strain blocks).

    Parameters are those of :class:`~ffdem.solvers.amg.AMGSolver`.
    """

    name = "amg"

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Build the hierarchy for A (as BSR with 12 × 12 blocks) with near-nullspace B (n, 6)."""
        if not (sp.isspmatrix_bsr(A) and A.blocksize == (BLOCK, BLOCK)):
            A = sp.bsr_matrix(A, blocksize=(BLOCK, BLOCK))
        super().factorize(A, near_nullspace)

"""The gauge of a floating solve, shared by the MPI scene scripts of this folder.

A floating model is solved with one block pinned (``setup.plan.pinned_block``)
and returned with zero mean rigid motion (docs/theory.md §7). To check a
returned solution against the serial matrix, take it back to the gauge of the
solve: subtract the rigid motion that moves the pinned block's six rigid DOFs.
"""

from __future__ import annotations

import numpy as np


def in_solve_gauge(q: np.ndarray, modes: np.ndarray, pin: int, ndof: int) -> np.ndarray:
    """``q`` less the rigid motion that carries the pinned block, shape (ndof·N,).

    Parameters
    ----------
    q : (ndof·N,) float
        Block DOFs (6 per rigid-block model, 12 with strains), m and rad.
    modes : (ndof·N, 6) float
        The six rigid-body modes in the same layout (zero strain rows).
    pin : int
        The pinned block.
    ndof : int
        DOFs per block; the first six of a block are its rigid DOFs.
    """
    rows = slice(ndof * pin, ndof * pin + 6)
    return q - modes @ np.linalg.solve(modes[rows], q[rows])

"""The rigid-body modes of a block system: the near-null space of its stiffness.

One builder for every path that needs it: the serial AMG solve, the Newton
preconditioner and the PETSc GAMG set-up (on a rank's own rows). A free block
system has exactly these six zero-energy modes; AMG and GAMG build their
coarse spaces from them (docs/solving.md).
"""

from __future__ import annotations

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray


def rigid_modes(
    system: BlockSystem, blocks: IntArray | None = None, center: FloatArray | None = None
) -> FloatArray:
    """The 6 rigid-body modes as columns, (6k, 6), scaled to be dimensionless.

    Column d < 3 is the translation ``u = e_d``; column 3 + d the rotation
    about ``center`` (default: the centroid x̄ of the selected blocks),
    ``u = e_d × (x − x̄) / L``, ``θ = e_d / L`` with L the model size. Rows are
    block DOFs in order.
    """
    idx = np.arange(system.n_blocks) if blocks is None else blocks
    x = system.centroids[idx]
    L = system.length_scale
    d = (x - (x.mean(axis=0) if center is None else center)) / L
    k = len(idx)
    B = np.zeros((k, 6, 6))
    B[:, 0:3, 0:3] = np.eye(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        B[:, 0:3, 3 + j] = np.cross(e, d)
        B[:, 3 + j, 3 + j] = 1.0 / L
    return B.reshape(6 * k, 6)


def near_nullspace(
    system: BlockSystem,
    blocks: IntArray,
    keep: np.ndarray | None = None,
    center: FloatArray | None = None,
) -> FloatArray:
    """Rigid-body modes (6k, 6) of ``blocks``, zero on the DOFs that are not kept.

    Parameters
    ----------
    system : BlockSystem
    blocks : (k,) int
        The blocks whose rows the matrix has (e.g. the active blocks of a
        :class:`~ffdem.assembly.pattern.BlockReducedPattern`, or a rank's).
    keep : (k, 6) or (6k,) bool, optional
        False on constrained DOFs (identity rows in the matrix); their rows of
        the modes are zeroed so that the modes stay in the free space.
    center : (3,) float, optional
        Centre of the rotations (default: the centroid of ``blocks``); the
        PETSc path passes the centroid of all blocks so that every rank's rows
        belong to the same six global vectors.
    """
    if len(blocks) == 0:  # no free block: no rows (and no centroid to rotate about)
        return np.zeros((0, 6))
    B = rigid_modes(system, blocks, center=center)
    if keep is not None:
        B[~np.asarray(keep).ravel()] = 0.0
    return B

"""Smoothed-aggregation AMG for deformable-block models (12 × 12 block rows).

The operator of a deformable model has one 12 × 12 block row per block (3
translations, 3 rotations, 6 strains). Aggregates are built exactly as for
rigid blocks (:func:`ffdem.solvers.amg.stiffness_aggregates`, the block
graph weighted by the translational trace ``|tr K_ab[:3, :3]|`` of each
off-diagonal block), so whole blocks are aggregated, and the near-nullspace
is still the 6 rigid-body modes per block with zero strain components: a
rigid motion strains nothing. The CG driver is :class:`~ffdem.solvers.amg.AMGSolver`'s.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from .amg import AMGSolver, stiffness_aggregates
from .amg_setup import DisposableModes, trace_weights

#: DOFs per block row.
BLOCK = 12


def block_weights(A: sp.bsr_matrix) -> sp.csr_matrix:
    """Block graph (k, k) weighted by ``|tr A_ab[:3, :3]|`` (diagonal left out)."""
    return trace_weights(A)


class DeformableAMGSolver(AMGSolver):
    """AMG-CG for BSR matrices with 12 × 12 blocks (deformable models).

    Parameters are those of :class:`~ffdem.solvers.amg.AMGSolver`; the
    ``strength`` option must be the default stiffness graph.
    """

    name = "amg"

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Build the hierarchy for A (BSR, 12 × 12 blocks) with near-nullspace B (n, 6)."""
        import pyamg

        if not (sp.isspmatrix_bsr(A) and A.blocksize == (BLOCK, BLOCK)):
            A = sp.bsr_matrix(A, blocksize=(BLOCK, BLOCK))
        opts: dict[str, Any] = dict(self.options)
        strength = opts.pop("strength")
        opts.pop("filter_weak_fraction")
        opts.pop("anisotropic")
        theta = float(strength[1].get("theta", 0.05)) if isinstance(strength, tuple) else 0.05
        aggs, strong = stiffness_aggregates(
            block_weights(A), theta, int(opts["max_coarse"]), int(opts["max_levels"])
        )
        if aggs:
            opts["strength"] = [("predefined", {"C": C}) for C in strong]
            opts["aggregate"] = [("predefined", {"AggOp": agg}) for agg in aggs]
            opts["max_levels"] = len(aggs) + 1
            opts["max_coarse"] = 1
        else:
            opts["max_levels"] = 1
        if isinstance(near_nullspace, DisposableModes):  # as AMGSolver takes them
            near_nullspace = near_nullspace.take()
        B = np.ones((A.shape[0], 1)) if near_nullspace is None else near_nullspace
        # pyamg starts its spectral-radius estimate from numpy's legacy global
        # generator: seeded here (and the caller's state put back) so that a
        # model's hierarchy, and so its answer, is the same from run to run
        # (unseeded, two runs of the 35³ validation case differed by 4e-11 in a session check).
        state = np.random.get_state()  # noqa: NPY002 - pyamg reads the legacy global state
        np.random.seed(0)  # noqa: NPY002
        try:
            with warnings.catch_warnings():
                # 6 candidates for 12-DOF blocks is deliberate: the rigid modes are the
                # near-nullspace, strains cost energy (pyamg warns about fewer B than
                # blocksize).
                warnings.filterwarnings("ignore", message="Having less target vectors")
                ml = pyamg.smoothed_aggregation_solver(A, B=B, **opts)
        finally:
            np.random.set_state(state)  # noqa: NPY002
        self._ml = ml
        self._A = A
        self.info = {
            "levels": len(ml.levels),
            "operator_complexity": float(ml.operator_complexity()),
            "grid_complexity": float(ml.grid_complexity()),
            "coarse_size": int(ml.levels[-1].A.shape[0]),
            "aggregates_reused": False,
            "filtered_smoothing": False,
        }

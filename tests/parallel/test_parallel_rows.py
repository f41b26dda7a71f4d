"""Gold test of PETSc's local row assembly, without MPI.

Why: ``local_block_rows`` is the fast path that lets every rank assemble only
its own block rows (ffdem/parallel/rows.py); it must reproduce the rows of the
serial K (ffdem/assembly/pattern.py, the reference) in the partitioned
numbering, for every rank of a layout, or the distributed solve is wrong where
no serial test can see it. Layouts are built here for several "ranks" in one
process, so the test needs neither MPI nor PETSc. ``apply_to_rows`` is checked
the same way against the serial condensation: the solution of the kept
identity-row system equals the condensed direct solve.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import loaded_model

from ffdem.analyses.common import prepare
from ffdem.assembly import face_frame_D, stiffness_pattern
from ffdem.assembly.constraints import apply_to_rows, kind_mean
from ffdem.parallel.partition import contiguous_layout, rcb
from ffdem.parallel.rows import local_block_rows


def _serial(model):
    s = model.system
    kn, ks = model.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    return D, stiffness_pattern(s).assemble_elastic(s, D).toarray()


@pytest.mark.parametrize("nparts", [1, 2, 3, 5])
def test_local_block_rows_match_the_serial_stiffness(nparts: int) -> None:
    model = loaded_model((4, 3, 3))
    s = model.system
    D, K = _serial(model)
    layout = contiguous_layout(rcb(s.centroids, nparts), nparts, "rcb")
    dof_old = (6 * layout.order[:, None] + np.arange(6)).ravel()  # new DOF -> old DOF
    K_new = K[np.ix_(dof_old, dof_old)]
    rows = []
    for r in range(nparts):
        lo, hi = layout.owned(r)
        indptr, indices, values = local_block_rows(s, D, layout, r)
        assert len(indptr) == hi - lo + 1
        for i in range(hi - lo):
            row = indices[indptr[i] : indptr[i + 1]]
            assert np.all(np.diff(row) > 0)  # sorted, no duplicates
        k = hi - lo
        A = sp.bsr_matrix((values, indices, indptr), shape=(6 * k, 6 * s.n_blocks)).toarray()
        rows.append(A)
    np.testing.assert_allclose(np.vstack(rows), K_new, rtol=1e-13, atol=1e-13 * np.abs(K).max())


def test_apply_to_rows_matches_the_serial_condensation() -> None:
    model = loaded_model((4, 3, 3))
    s = model.system
    model.prescribe([s.n_blocks - 1], (1e-4, 0.0, -2e-4))
    setup = prepare(model)
    D, K = _serial(model)
    layout = contiguous_layout(rcb(s.centroids, 2), 2, "rcb")
    cons, pres = setup.plan.constrained[layout.order], setup.prescribed[layout.order]
    diag = kind_mean(np.full(6, 3.0), np.full(6, 2))  # any positive scale will do
    blocks, rhs = [], []
    for r in range(2):
        lo, hi = layout.owned(r)
        indptr, indices, values = local_block_rows(s, D, layout, r)
        loads = setup.loads[layout.order[lo:hi]]
        rhs.append(apply_to_rows(indptr, indices, values, lo, cons, pres, loads, diag))
        shape = (6 * (hi - lo), 6 * s.n_blocks)
        blocks.append(sp.bsr_matrix((values, indices, indptr), shape=shape).toarray())
    x_new = np.linalg.solve(np.vstack(blocks), np.concatenate(rhs).ravel()).reshape(-1, 6)
    x = np.empty_like(x_new)
    x[layout.order] = x_new
    # Reference: the serial condensation K_ff q_f = F_f − K_fc q_c.
    free = setup.free_mask
    q = setup.prescribed.ravel().copy()
    q[free] = np.linalg.solve(K[np.ix_(free, free)], (setup.loads.ravel() - K @ q)[free])
    np.testing.assert_allclose(x.ravel(), q, rtol=1e-9, atol=1e-9 * np.abs(q).max())

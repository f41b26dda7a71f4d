"""Memory-lean paths against their gold references (issue 17: K held once, no
nnz-sized temporaries after assembly, int32 indices while they fit).

Each lean path is checked against the plain computation it replaces, and a
traced-allocation check shows that the temporary it removes is really gone
(the check fails on the old path).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem.assembly import face_frame_D, stiffness_pattern
from ffdem.assembly import kinematics as kin
from ffdem.assembly.constraints import identity_rows
from ffdem.assembly.stress import block_stress, contact_mean_tractions, face_traction_stress
from ffdem.solvers import accuracy


def _system_and_K(
    shape: tuple[int, int, int] = (5, 4, 3),
) -> tuple[ffdem.BlockSystem, sp.bsr_matrix]:
    s = ffdem.box_grid(shape, (1.0, 0.7, 1.3))
    m = s.contacts.n_contacts
    rng = np.random.default_rng(3)
    D = face_frame_D(s.contacts.normals, rng.uniform(1e9, 2e9, m), rng.uniform(3e8, 6e8, m))
    return s, stiffness_pattern(s).assemble_elastic(s, D)


def _old_identity_rows(data, indptr, indices, diag, keep):  # the replaced formula, verbatim
    k = len(indptr) - 1
    rows = np.repeat(np.arange(k), np.diff(indptr))
    w = keep.astype(float)
    data = data * (w[rows][:, :, None] * w[indices][:, None, :])
    dg = np.einsum("kii->ki", data[diag])
    sums = np.where(keep, dg, 0.0).sum(axis=0)
    from ffdem.assembly.constraints import kind_mean

    scale6 = kind_mean(sums, keep.sum(axis=0))
    i_blk, i_dof = np.nonzero(~keep)
    data[diag[i_blk], i_dof, i_dof] = scale6[i_dof]
    return data


@pytest.mark.parametrize("case", ["all free", "partly fixed blocks", "fixed base"])
def test_reduced_matrix_in_place_equals_copy(case: str) -> None:
    """matrix(K, overwrite=True) builds bit for bit the matrix of the copying path,
    for every kind of free set (identity rows of partly fixed blocks included)."""
    s, K = _system_and_K()
    free = np.ones(s.n_dofs, dtype=bool)
    if case != "all free":
        free[:36] = False  # six whole blocks: left out, so the kept blocks move
    if case == "partly fixed blocks":
        free[6 * 10 + 2] = free[6 * 17 + 4] = free[6 * 17 + 5] = False
    red = stiffness_pattern(s).reduced_blocks(free)
    ref = red.matrix(K)
    data_before = K.data.copy()
    gold = sp.bsr_matrix(
        (
            _old_identity_rows(data_before[red.take], red.indptr, red.indices, red.diag, red.keep),
            red.indices,
            red.indptr,
        ),
        shape=ref.shape,
    )
    lean = red.matrix(K, overwrite=True)
    assert np.shares_memory(lean.data, K.data)  # K's storage, not a copy
    assert lean.indices is red.indices
    np.testing.assert_array_equal(lean.data, ref.data)
    np.testing.assert_array_equal(lean.toarray(), gold.toarray())


def test_identity_rows_touches_only_constrained_blocks() -> None:
    """identity_rows equals the replaced formula, and in place it allocates far less
    than one copy of the data (the old formula made two)."""
    s, K = _system_and_K((12, 12, 12))
    free = np.ones(s.n_dofs, dtype=bool)
    free[6 * 5 + 1] = False
    red = stiffness_pattern(s).reduced_blocks(free)
    data = K.data[red.take]
    gold = _old_identity_rows(data, red.indptr, red.indices, red.diag, red.keep)
    tracemalloc.start()
    try:
        out = identity_rows(data, red.indptr, red.indices, red.diag, red.keep, overwrite=True)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert out is data
    np.testing.assert_array_equal(out, gold)
    assert peak < 0.2 * data.nbytes


def test_abs_matvec_equals_abs_product(monkeypatch) -> None:
    """|A| y by row slices equals abs(A) @ y (BSR and CSR), and its traced peak is a
    small fraction of A's values (abs(A) copies them all)."""
    monkeypatch.setattr(accuracy, "_ROWS_PER_SLICE", 300)
    _, K = _system_and_K((14, 14, 14))
    y = np.random.default_rng(0).normal(size=K.shape[0])
    for A in (K, K.tocsr()):
        ref = abs(A) @ y
        # numba: tests/assembly/test_post_kernels.py
        got = accuracy.abs_matvec(A, y, use_numba=False)
        np.testing.assert_allclose(got, ref, rtol=1e-14, atol=0)
    tracemalloc.start()
    try:
        accuracy.abs_matvec(K, y, use_numba=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 0.5 * K.data.nbytes


def _has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize(
    "nb",
    [False, pytest.param(True, marks=pytest.mark.skipif(not _has_numba(), reason="no numba"))],
)
def test_post_processing_chunks_equal_one_pass(monkeypatch, nb: bool) -> None:
    """Tractions, forces, stress and mean tractions over many point chunks equal the one-pass
    values (tractions exactly; sums to rounding, as they are split at the chunk ends), on
    both back ends."""
    s = ffdem.box_grid((6, 5, 4), 1.0)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(s.n_blocks, 6)) * 1e-4
    m = s.contacts.n_contacts
    D = face_frame_D(s.contacts.normals, rng.uniform(1e9, 2e9, m), rng.uniform(3e8, 6e8, m))
    assert len(kin.point_chunks(s)) == 1
    tau = kin.elastic_tractions(s, q, D, use_numba=nb)
    gold = np.einsum("qij,qj->qi", D[s.contacts.qp_face], kin.relative_displacement(s, q))
    np.testing.assert_allclose(tau, gold, rtol=1e-14, atol=1e-14 * np.abs(gold).max())

    def sums() -> tuple[np.ndarray, ...]:
        return (
            kin.gather_point_forces(s, tau, use_numba=nb),
            block_stress(s, tau, use_numba=nb),
            face_traction_stress(s, tau, use_numba=nb),
            *contact_mean_tractions(s, tau, use_numba=nb),
        )

    one = sums()
    monkeypatch.setattr(kin, "POINT_CHUNK", 37)
    chunks = kin.point_chunks(s)
    assert len(chunks) > 10
    # Chunks cover all points, end on face boundaries.
    assert chunks[0][0] == 0 and chunks[-1][1] == len(s.contacts.qp_face)
    assert all(b == c for (_, b), (c, _) in zip(chunks[:-1], chunks[1:], strict=True))
    assert set(np.array(chunks).ravel()) <= set(s.contacts.qp_offsets.tolist())
    np.testing.assert_array_equal(kin.elastic_tractions(s, q, D, use_numba=nb), tau)
    for a, b in zip(sums(), one, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_pattern_indices_are_int32() -> None:
    """The pattern's slot table, incidence lists, BSR indices and reduced ``take``
    are int32 while they fit (half the bytes of int64)."""
    s, K = _system_and_K()
    p = stiffness_pattern(s)
    assert p.slots.dtype == np.int32 and p.indices.dtype == np.int32
    assert p.indptr.dtype == np.int32
    assert p.incidence[0].dtype == np.int32 and p.incidence[1].dtype == np.int32
    free = np.ones(s.n_dofs, dtype=bool)
    free[:6] = False
    assert p.reduced_blocks(free).take.dtype == np.int32
    assert p.reduced(free).take.dtype == np.int32


def test_solve_result_unchanged_by_lean_paths() -> None:
    """An AMG solve on the K_ff built in K's own storage gives the direct solution
    (the direct path keeps its own copies, so this compares the two routes)."""
    from ffdem.benchmarks.scenes import build_scene

    model = build_scene("column", 300)
    amg = ffdem.solve(model, method="amg", tol=1e-10)
    direct = ffdem.solve(build_scene("column", 300), method="direct")
    np.testing.assert_allclose(
        amg.displacement, direct.displacement, atol=1e-8 * np.abs(direct.displacement).max()
    )

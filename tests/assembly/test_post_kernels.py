"""The numba post-processing kernels against their numpy references (gold reference for
every fast path): point tractions, block and face-traction stresses, mean contact
tractions, block forces, the one-pass ``read_out`` of ``finish``, and ``|A| y`` of the
residual floor.

The kernels add every sum in its reference's order, so the tolerances are a few
units of rounding (relative 1e-14 of the largest entry), far below any physical
difference: a kernel that dropped a point, swapped a block or a lever arm, or
mis-signed block b's share would be off by O(1).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem.analyses.common import elastic_springs, finish, prepare
from ffdem.assembly import face_frame_D, stiffness_pattern
from ffdem.assembly import kinematics as kin
from ffdem.assembly import stress as st
from ffdem.solvers import accuracy

numba = pytest.importorskip("numba")

RTOL = 1e-14


def _close(fast: np.ndarray, ref: np.ndarray) -> None:
    assert fast.shape == ref.shape
    np.testing.assert_allclose(fast, ref, rtol=RTOL, atol=RTOL * np.abs(ref).max())


def _mixed() -> ffdem.BlockSystem:
    from conftest import mixed_mesh

    return ffdem.from_meshio(mixed_mesh())  # 7 and 9 points on different faces


SYSTEMS = {
    "grid": lambda: ffdem.box_grid((5, 4, 3), (1.0, 0.7, 1.3), origin=(2.0, -1.0, 0.5)),
    "mixed": _mixed,
}


def _state(s: ffdem.BlockSystem, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(s.n_blocks, 6)) * 1e-4
    m = s.contacts.n_contacts
    D = face_frame_D(s.contacts.normals, rng.uniform(1e9, 2e9, m), rng.uniform(3e8, 6e8, m))
    dyads = rng.normal(size=(s.n_blocks, 3, 3))
    couples = rng.normal(size=(s.n_blocks, 3, 3))
    return q, D, dyads, couples


@pytest.mark.parametrize("kind", sorted(SYSTEMS))
@pytest.mark.parametrize("chunk", [None, 37])
def test_stress_kernels_match_numpy(kind: str, chunk: int | None, monkeypatch) -> None:
    """Every public read-out, numba = numpy, in one chunk and in many (the dyad sums are
    subtracted chunk by chunk in both); tractions also against D δ written out."""
    s = SYSTEMS[kind]()
    if chunk is not None:
        monkeypatch.setattr(kin, "POINT_CHUNK", chunk)
        assert len(kin.point_chunks(s)) > 3
    q, D, dyads, couples = _state(s)
    tau = kin.elastic_tractions(s, q, D, use_numba=True)
    _close(tau, kin.elastic_tractions(s, q, D, use_numba=False))
    gold = np.einsum("qij,qj->qi", D[s.contacts.qp_face], kin.relative_displacement(s, q, False))
    _close(tau, gold)
    _close(
        st.block_stress(s, tau, dyads, use_numba=True),
        st.block_stress(s, tau, dyads, use_numba=False),
    )
    _close(
        st.face_traction_stress(s, tau, dyads, couples, use_numba=True),
        st.face_traction_stress(s, tau, dyads, couples, use_numba=False),
    )
    _close(st.face_resultants(s, tau, use_numba=True), st.face_resultants(s, tau, use_numba=False))
    for fast, ref in zip(
        st.contact_mean_tractions(s, tau, use_numba=True),
        st.contact_mean_tractions(s, tau, use_numba=False),
        strict=True,
    ):
        _close(fast, ref)


@pytest.mark.parametrize("kind", sorted(SYSTEMS))
def test_read_out_equals_the_functions_one_by_one(kind: str) -> None:
    """The one-pass read_out gives what block_stress, face_traction_stress,
    contact_mean_tractions and gather_point_forces give separately, on both back ends;
    its forces are those of the numba gather kernel the solve used before, bit for bit."""
    s = SYSTEMS[kind]()
    q, D, dyads, couples = _state(s, 1)
    tau = kin.elastic_tractions(s, q, D, use_numba=False)
    for nb in (True, False):
        out = st.read_out(s, tau, dyads, couples, use_numba=nb)
        _close(out.stress, st.block_stress(s, tau, dyads, use_numba=False))
        _close(out.recovered, st.face_traction_stress(s, tau, dyads, couples, use_numba=False))
        sn, ss = st.contact_mean_tractions(s, tau, use_numba=False)
        _close(out.normal, sn)
        _close(out.shear, ss)
        _close(out.forces, kin.gather_point_forces(s, tau, use_numba=False))
    fast = st.read_out(s, tau, dyads, couples, use_numba=True)
    np.testing.assert_array_equal(fast.forces, kin.gather_point_forces(s, tau, use_numba=True))


def test_read_out_stress_is_the_love_weber_sum_written_out() -> None:
    """Independent gold: σ_b from the defining double sum, one point at a time in
    plain Python (docs/theory.md §5), for the numba pass."""
    s = ffdem.box_grid((3, 2, 2), (1.0, 0.7, 1.3))
    q, D, dyads, _ = _state(s, 2)
    tau = kin.elastic_tractions(s, q, D, use_numba=True)
    c = s.contacts
    x = s.local.contact_qp
    cent = s.local.centroids
    want = np.array(dyads, copy=True)
    for p in range(len(c.qp_face)):
        a, b = c.pairs[c.qp_face[p]]
        f = c.qp_weights[p] * tau[p]
        want[a] += np.outer(x[p] - cent[a], f)
        want[b] -= np.outer(x[p] - cent[b], f)
    want = 0.5 * (want + want.transpose(0, 2, 1)) / s.volumes[:, None, None]
    got = st.read_out(s, tau, dyads, use_numba=True).stress
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_finish_same_result_without_numba(monkeypatch) -> None:
    """finish (every solve's result) gives the same fields with FFDEM_NO_NUMBA=1
    (the numpy references) as with the numba kernels, for one floating seed state."""
    from ffdem.benchmarks.scenes import build_scene

    model = build_scene("seed", 300)
    setup = prepare(model)
    rng = np.random.default_rng(4)
    dofs = rng.normal(size=(model.system.n_blocks, 6)) * 1e-5
    D = elastic_springs(model)
    fast = finish(setup, dofs, kin.elastic_tractions(model.system, dofs, D, use_numba=True))
    monkeypatch.setenv("FFDEM_NO_NUMBA", "1")
    ref = finish(setup, dofs, kin.elastic_tractions(model.system, dofs, D))
    for name in (
        "stress",
        "recovered_stress",
        "contact_normal_stress",
        "contact_shear_stress",
        "reactions",
        "displacement",
        "rotation",
    ):
        _close(getattr(fast, name), getattr(ref, name))


@pytest.mark.parametrize("fmt", ["bsr", "csr"])
def test_abs_matvec_kernel_equals_abs_product(fmt: str) -> None:
    """|A| y read in place equals abs(A) @ y (scipy's own sums) for BSR and CSR."""
    s = ffdem.box_grid((6, 5, 4), 1.0)
    m = s.contacts.n_contacts
    rng = np.random.default_rng(5)
    D = face_frame_D(s.contacts.normals, rng.uniform(1e9, 2e9, m), rng.uniform(3e8, 6e8, m))
    K = stiffness_pattern(s).assemble_elastic(s, D)
    A = K if fmt == "bsr" else K.tocsr()
    y = rng.normal(size=A.shape[0])
    ref = abs(A) @ y
    _close(accuracy.abs_matvec(A, y, use_numba=True), ref)
    _close(accuracy.abs_matvec(A, y, use_numba=False), ref)
    # Rectangular, with an empty row: the kernel sizes its output from A's shape.
    C = K.tocsr()
    keep = np.ones(C.shape[0] // 2, dtype=bool)
    keep[3] = False
    R = sp.csr_matrix(sp.diags(keep.astype(float)) @ C[: len(keep)])
    R.eliminate_zeros()
    assert R.indptr[4] == R.indptr[3]
    _close(accuracy.abs_matvec(R, y, use_numba=True), abs(R) @ y)

"""Assembly: fast paths against their gold references, and the fixed pattern."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
from conftest import global_K, hex_to_tets

import ffdem
from ffdem.assembly import (
    assemble,
    contact_stiffness,
    contact_stiffness_points,
    face_frame_D,
    point_B,
    stiffness_pattern,
)


def _tet_system() -> ffdem.BlockSystem:
    g = ffdem.box_grid((2, 2, 1), (1.0, 0.8, 1.2))
    pts = np.array(g.mesh_points)
    pts[:, 0] += 0.1 * pts[:, 1] ** 2  # shear the grid so faces are not axis-aligned
    return ffdem.from_meshio(meshio.Mesh(pts, [("tetra", hex_to_tets(pts, g.mesh_cells[0][1]))]))


def test_moment_fast_path_equals_point_quadrature(rng: np.random.Generator) -> None:
    """The moment-based K_c equals Σ w Bᵀ D B summed point by point (gold reference)."""
    for s in (ffdem.box_grid((3, 2, 2), (1.0, 0.5, 2.0)), _tet_system()):
        kn = rng.uniform(1e8, 1e9, s.contacts.n_contacts)
        ks = rng.uniform(1e8, 1e9, s.contacts.n_contacts)
        D = face_frame_D(s.contacts.normals, kn, ks)
        fast = contact_stiffness(s, D)
        gold = contact_stiffness_points(s, D[s.contacts.qp_face])
        np.testing.assert_allclose(fast, gold, rtol=1e-11, atol=1e-11 * abs(gold).max())
        # And an explicit loop over single points agrees too.
        B = point_B(s)
        c = 1
        sl = slice(s.contacts.qp_offsets[c], s.contacts.qp_offsets[c + 1])
        loop = sum(
            w * b.T @ D[c] @ b for w, b in zip(s.contacts.qp_weights[sl], B[sl], strict=True)
        )
        np.testing.assert_allclose(fast[c], loop, rtol=1e-11, atol=1e-11 * abs(loop).max())


def test_point_path_chunking_matches_single_chunk(rng: np.random.Generator, monkeypatch) -> None:
    """Chunked evaluation gives the same matrices as one chunk."""
    import ffdem.assembly.stiffness as st

    s = ffdem.box_grid((4, 3, 2), 1.0)
    Dp = rng.normal(size=(len(s.contacts.qp_weights), 3, 3))
    one = contact_stiffness_points(s, Dp)
    monkeypatch.setattr(st, "_CHUNK", 10)
    np.testing.assert_allclose(contact_stiffness_points(s, Dp), one, rtol=1e-13, atol=1e-13)


def test_pattern_built_once_and_refilled() -> None:
    """New stiffness values reuse the pattern: same object, same index arrays, new values."""
    s = ffdem.box_grid((3, 3, 3), 1.0)
    p1 = stiffness_pattern(s)
    n = s.contacts.normals
    K1 = p1.to_csr(
        assemble(
            s, contact_stiffness(s, face_frame_D(n, np.full(len(n), 1e9), np.full(len(n), 1e8)))
        )
    )
    K2 = p1.to_csr(
        assemble(
            s, contact_stiffness(s, face_frame_D(n, np.full(len(n), 2e9), np.full(len(n), 1e8)))
        )
    )
    assert stiffness_pattern(s) is p1
    assert K1.indices is K2.indices and K1.indptr is K2.indptr
    assert not np.allclose(K1.data, K2.data)
    # Explicit zeros are kept: a zero stiffness on every contact keeps the structure.
    K0 = p1.to_csr(assemble(s, np.zeros((s.contacts.n_contacts, 12, 12))))
    assert K0.nnz == K1.nnz and K0.indices is K1.indices


def test_sparse_K_equals_dense_assembly() -> None:
    """The scatter into the block pattern equals a dense loop over contacts."""
    s = ffdem.box_grid((2, 2, 2), (1.0, 2.0, 0.5))
    m = ffdem.Model(s, ffdem.Elastic(1e9, 2e8))
    K, D = global_K(m)
    Kc = contact_stiffness(s, D)
    dense = np.zeros((s.n_dofs, s.n_dofs))
    for c, (a, b) in enumerate(s.contacts.pairs):
        idx = np.r_[6 * a : 6 * a + 6, 6 * b : 6 * b + 6]
        dense[np.ix_(idx, idx)] += Kc[c]
    np.testing.assert_allclose(K.toarray(), dense, rtol=1e-14, atol=1e-14 * abs(dense).max())


# ---------------------------------------------------------------- lean assembly


def _has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


BACKENDS = [
    False,
    pytest.param(True, marks=pytest.mark.skipif(not _has_numba(), reason="numba is not installed")),
]


def _lean_system(kind: str) -> ffdem.BlockSystem:
    from conftest import mixed_mesh

    if kind == "grid":
        return ffdem.box_grid((4, 3, 3), (1.0, 0.7, 1.3), origin=(2.0, -1.0, 0.5))
    if kind == "grid-3x3":  # 3 × 3 Gauss points per face (nonlinear joints)
        return ffdem.box_grid((3, 2, 2), (1.0, 0.7, 1.3), face_points=3)
    if kind == "tetra":
        return _tet_system()
    return ffdem.from_meshio(mixed_mesh())


def _random_spd(rng: np.random.Generator, m: int) -> np.ndarray:
    """Random symmetric positive definite 3 × 3 spring matrices, Pa/m (not face-aligned)."""
    X = rng.normal(size=(m, 3, 3))
    return 1e8 * (X @ X.transpose(0, 2, 1) + 0.5 * np.eye(3))


@pytest.mark.parametrize("use_numba", BACKENDS)
@pytest.mark.parametrize("kind", ["grid", "grid-3x3", "tetra", "mixed"])
def test_lean_assembly_equals_dense_path(
    kind: str, use_numba: bool, rng: np.random.Generator
) -> None:
    """assemble_elastic equals fill(contact_stiffness(...)) to rounding, same index arrays."""
    s = _lean_system(kind)
    p = stiffness_pattern(s)
    m = s.contacts.n_contacts
    for D in (
        face_frame_D(s.contacts.normals, rng.uniform(1e8, 1e9, m), rng.uniform(1e8, 1e9, m)),
        _random_spd(rng, m),
    ):
        dense = p.fill(contact_stiffness(s, D), use_numba=False)
        lean_K = p.assemble_elastic(s, D, use_numba=use_numba)
        assert lean_K.indices is dense.indices and lean_K.indptr is dense.indptr
        np.testing.assert_allclose(
            lean_K.data, dense.data, rtol=1e-12, atol=1e-13 * abs(dense.data).max()
        )
        # And against the independent point quadrature (no moment formula at all).
        gold = p.fill(contact_stiffness_points(s, D[s.contacts.qp_face]), use_numba=False)
        np.testing.assert_allclose(
            lean_K.data, gold.data, rtol=1e-11, atol=1e-12 * abs(gold.data).max()
        )


@pytest.mark.parametrize("kind", ["grid", "mixed"])
def test_numba_and_numpy_paths_agree(kind: str, rng: np.random.Generator) -> None:
    """Both back ends of fill and assemble_elastic (with an override) give one matrix."""
    pytest.importorskip("numba")
    s = _lean_system(kind)
    p = stiffness_pattern(s)
    m = s.contacts.n_contacts
    D = _random_spd(rng, m)
    Kc = rng.normal(size=(m, 12, 12))
    idx = np.sort(rng.choice(m, m // 3, replace=False))
    K_idx = rng.normal(size=(len(idx), 12, 12))
    for make in (
        lambda nb: p.fill(Kc, use_numba=nb),
        lambda nb: p.assemble_elastic(s, D, use_numba=nb),
        lambda nb: p.assemble_elastic(s, D, (idx, K_idx), use_numba=nb),
    ):
        a, b = make(False), make(True)
        assert a.indices is b.indices
        np.testing.assert_allclose(b.data, a.data, rtol=1e-13, atol=1e-14 * abs(a.data).max())


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_override_replaces_contacts(use_numba: bool, rng: np.random.Generator) -> None:
    """override=(idx, K_idx) equals the dense path with K[idx] replaced (nonsymmetric K_idx);
    K_idx from the compact spring matrices of those contacts' points is the same."""
    s = _lean_system("mixed")
    p = stiffness_pattern(s)
    m = s.contacts.n_contacts
    D = face_frame_D(s.contacts.normals, rng.uniform(1e8, 1e9, m), rng.uniform(1e8, 1e9, m))
    idx = np.array([0, 3, m - 1])
    Dp = rng.normal(size=(len(s.contacts.qp_weights), 3, 3)) * 1e8  # nonsymmetric tangents
    K_idx = contact_stiffness_points(s, Dp, idx)
    # The same from the compact spring matrices of these contacts' points only.
    off = s.contacts.qp_offsets
    pts = np.concatenate([np.arange(off[i], off[i + 1]) for i in idx])
    np.testing.assert_array_equal(contact_stiffness_points(s, Dp[pts], idx, compact=True), K_idx)
    K_all = contact_stiffness(s, D)
    K_all[idx] = K_idx
    dense = p.fill(K_all, use_numba=False)
    lean_K = p.assemble_elastic(s, D, override=(idx, K_idx), use_numba=use_numba)
    np.testing.assert_allclose(
        lean_K.data, dense.data, rtol=1e-12, atol=1e-13 * abs(dense.data).max()
    )
    assert not np.allclose(lean_K.data, p.assemble_elastic(s, D).data)
    with pytest.raises(ValueError, match="unique"):
        p.assemble_elastic(s, D, override=(np.array([1, 1]), K_idx[:2]))


def test_shared_block_pair_path_equals_assignment_path(monkeypatch, rng) -> None:
    """The add.at path for contacts sharing a block pair gives the assignment path's K."""
    s = _lean_system("grid")
    p = stiffness_pattern(s)
    assert p.offdiag_unique
    D = _random_spd(rng, s.contacts.n_contacts)
    unique = p.assemble_elastic(s, D, use_numba=False)
    monkeypatch.setattr(p, "offdiag_unique", False)
    shared = p.assemble_elastic(s, D, use_numba=False)
    np.testing.assert_array_equal(shared.data, unique.data)


def test_numpy_chunking_matches_single_chunk(monkeypatch, rng: np.random.Generator) -> None:
    """Many small numpy chunks give the same K as one chunk."""
    import ffdem.assembly.lean as lean

    s = _lean_system("mixed")
    p = stiffness_pattern(s)
    D = _random_spd(rng, s.contacts.n_contacts)
    monkeypatch.setattr(lean, "chunk_size", lambda m: m)
    one = p.assemble_elastic(s, D, use_numba=False).data
    monkeypatch.setattr(lean, "chunk_size", lambda m: 3)
    many = p.assemble_elastic(s, D, use_numba=False).data
    np.testing.assert_allclose(many, one, rtol=1e-14, atol=1e-14 * abs(one).max())


def test_no_numba_env_selects_numpy(monkeypatch) -> None:
    """FFDEM_NO_NUMBA=1 makes the default back end numpy."""
    from ffdem.assembly import lean

    monkeypatch.setenv("FFDEM_NO_NUMBA", "1")
    assert not lean.numba_available()
    assert lean.resolve_backend(None) is False
    monkeypatch.setenv("FFDEM_NO_NUMBA", "0")
    assert lean.numba_available() == _has_numba()


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_assembly_peak_memory_within_twice_the_matrix(use_numba: bool) -> None:
    """Traced peak allocation of assemble_elastic ≤ 2× the BSR data it returns (the matrix
    itself is 1×); the old (M, 12, 12) path is far above, so the check can fail."""
    import tracemalloc

    s = ffdem.box_grid((12, 12, 12), 1.0)
    p = stiffness_pattern(s)
    m = s.contacts.n_contacts
    D = face_frame_D(s.contacts.normals, np.full(m, 1e9), np.full(m, 4e8))
    p.assemble_elastic(s, D, use_numba=use_numba)  # numba: compile or load outside the trace
    tracemalloc.start()
    try:
        K = p.assemble_elastic(s, D, use_numba=use_numba)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        del K
        old = p.fill(contact_stiffness(s, D), use_numba=False)
        _, peak_old = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= 2.0 * old.data.nbytes
    assert peak_old > 2.0 * old.data.nbytes


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_lean_tangent_equals_dense_tangent(use_numba: bool, rng: np.random.Generator) -> None:
    """joints.tangent_stiffness (override path) equals fill(tangent_contact_stiffness)."""
    from ffdem.assembly.joints import joint_response, tangent_contact_stiffness, tangent_stiffness
    from ffdem.laws.constitutive import STICK, History, point_laws

    s = ffdem.box_grid((3, 3, 2), 1.0)
    mc = ffdem.MohrCoulomb(kn=2e9, ks=8e8, friction_angle=30.0, cohesion=1e4, tensile_strength=5e3)
    law = point_laws([mc], np.zeros(s.contacts.n_contacts, dtype=np.int64), s)
    dofs = rng.normal(size=(s.n_blocks, 6)) * 1e-5
    resp = joint_response(s, law, dofs, History.initial(len(s.contacts.qp_weights))).local
    n_inelastic = int(np.sum(np.bincount(s.contacts.qp_face, resp.state != STICK) > 0))
    assert 0 < n_inelastic < s.contacts.n_contacts  # both paths are exercised
    dense = stiffness_pattern(s).fill(tangent_contact_stiffness(s, law, resp), use_numba=False)
    lean_K = tangent_stiffness(s, law, resp, use_numba=use_numba)
    np.testing.assert_allclose(
        lean_K.data, dense.data, rtol=1e-12, atol=1e-13 * abs(dense.data).max()
    )


def test_without_numba_numpy_is_used(monkeypatch) -> None:
    """With numba missing the default is numpy and asking for numba says how to get it."""
    from ffdem.assembly import _backend, lean

    # The loader that every back-end choice asks (lean's names are re-exports of _backend's).
    monkeypatch.setattr(_backend, "numba_kernels", lambda: None)
    assert not lean.numba_available()
    assert lean.resolve_backend(None) is False
    with pytest.raises(ImportError, match="ffdem\\[fast\\]"):
        lean.resolve_backend(True)
    s = ffdem.box_grid((2, 2, 1), 1.0)
    D = face_frame_D(s.contacts.normals, np.full(4, 1e9), np.full(4, 1e8))
    K = stiffness_pattern(s).assemble_elastic(s, D).toarray()  # default back end: numpy
    ref = assemble(s, contact_stiffness(s, D)).toarray()
    np.testing.assert_allclose(K, ref, rtol=1e-12, atol=1e-13 * abs(ref).max())


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_refill_in_place(use_numba: bool, rng: np.random.Generator) -> None:
    """out=K overwrites K's values in place with exactly a fresh assembly's."""
    s = _lean_system("mixed")
    p = stiffness_pattern(s)
    D1, D2 = _random_spd(rng, s.contacts.n_contacts), _random_spd(rng, s.contacts.n_contacts)
    K = p.assemble_elastic(s, D1, use_numba=use_numba)
    buf = K.data
    fresh = p.assemble_elastic(s, D2, use_numba=use_numba)
    again = p.assemble_elastic(s, D2, use_numba=use_numba, out=K)
    assert again is K and K.data is buf and K.indices is p.indices
    np.testing.assert_array_equal(K.data, fresh.data)
    g = _lean_system("grid")
    other = stiffness_pattern(g).assemble_elastic(g, _random_spd(rng, g.contacts.n_contacts))
    with pytest.raises(ValueError, match="this pattern"):
        p.assemble_elastic(s, D2, out=other)

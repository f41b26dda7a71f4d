"""Assembly: fast paths against their gold references, and the fixed pattern."""

from __future__ import annotations

import meshio
import numpy as np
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

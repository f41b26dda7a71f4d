"""The lean box-grid builder against the whole-array one it replaced (gold reference).

``ffdem.box_grid`` builds its contact faces in pieces into arrays sized for
all faces and hands them to the block system without copies
(docs/performance.md, "Memory: where the peak is, per DOF"). Geometry is
what every result depends on, so the new builder must give the very bits of
the old one (``grid_ref.box_grid_ref``): every array of the system, its
model-local geometry and its cell sets, on cubic and non-cubic grids, one
block thick, several origins (zero, negative, georeferenced), spacings and
face rules, and with more faces than one piece so that the piecing is used.
"""

from __future__ import annotations

import numpy as np
import pytest
from grid_ref import box_grid_ref

import ffdem
from ffdem.geometry import grid
from ffdem.geometry.faces import FaceSet


def _same(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Equal dtype, shape and bytes (so -0.0 and +0.0 differ, NaNs must match)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype, f"{what}: dtype {a.dtype} != {b.dtype}"
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    assert a.tobytes() == b.tobytes(), f"{what}: values differ"


def _faces(new, old, what: str) -> None:
    for k in FaceSet.__dataclass_fields__:
        a, b = getattr(new, k), getattr(old, k)
        if what == "contacts" and k == "qp_face":
            # The one deliberate change since the reference: the grid's contact
            # faces number their points in int32 (0.1 GB at 10⁶ blocks,
            # docs/performance.md); the numbers themselves must be the same.
            assert a.dtype == np.int32, f"{what}.{k}: dtype {a.dtype}"
            a = a.astype(b.dtype)
        _same(a, b, f"{what}.{k}")


def assert_identical(new: ffdem.BlockSystem, old: ffdem.BlockSystem) -> None:
    """Every array of two block systems equal bit for bit."""
    for k in ("centroids", "volumes", "mesh_points"):
        _same(getattr(new, k), getattr(old, k), k)
    _faces(new.contacts, old.contacts, "contacts")
    _same(new.contacts.pairs, old.contacts.pairs, "contacts.pairs")
    _faces(new.boundary, old.boundary, "boundary")
    _same(new.boundary.blocks, old.boundary.blocks, "boundary.blocks")
    assert [t for t, _ in new.mesh_cells] == [t for t, _ in old.mesh_cells]
    for (_, a), (_, b) in zip(new.mesh_cells, old.mesh_cells, strict=True):
        _same(a, b, "mesh_cells")
    assert list(new.cell_sets) == list(old.cell_sets)
    for k in old.cell_sets:
        _same(new.cell_sets[k], old.cell_sets[k], f"cell_sets[{k}]")
    assert (new.local_geometry is None) == (old.local_geometry is None)
    for k in ("origin", "centroids", "contact_centroids", "contact_qp", "boundary_qp"):
        _same(getattr(new.local, k), getattr(old.local, k), f"local.{k}")


CASES = [
    ((1, 1, 1), 1.0, (0.0, 0.0, 0.0), {}),
    ((2, 1, 1), 1.0, (0.0, 0.0, 0.0), {}),
    ((3, 3, 3), 2.0, (0.0, 0.0, 0.0), {}),
    ((5, 3, 2), (1.0, 1.2, 0.9), (0.0, 0.0, 0.0), {}),
    ((4, 1, 6), (0.3, 7.0, 1e-3), (-5.0, 2.5, 0.0), {}),
    ((7, 5, 3), 0.1, (0.1, 0.2, 0.3), {"face_rule": "gauss"}),
    ((3, 4, 5), (2.0, 1.0, 0.5), (0.0, 0.0, 0.0), {"face_points": 4}),
    ((6, 2, 3), 1.7, (0.0, 0.0, 0.0), {"face_rule": "gauss", "face_points": 3}),
    ((4, 4, 4), 2.0, (4.5e5, 5.4e6, 312.0), {}),  # georeferenced: local ≠ global
    ((9, 7, 5), (1.0, 1.0, 0.1), (0.0, 0.0, 0.0), {"face_rule": "gauss"}),
]


@pytest.mark.parametrize(("shape", "spacing", "origin", "kw"), CASES)
def test_box_grid_bitwise_as_reference(shape, spacing, origin, kw) -> None:
    """Small grids (one piece): the same bits as the whole-array builder."""
    assert_identical(
        ffdem.box_grid(shape, spacing, origin, **kw), box_grid_ref(shape, spacing, origin, **kw)
    )


@pytest.mark.parametrize(
    ("shape", "spacing", "origin", "kw"),
    [
        ((13, 11, 9), (1.0, 1.2, 0.9), (0.0, 0.0, 0.0), {}),
        ((21, 5, 8), 2.0, (-3.0, 1e3, 7.0), {"face_rule": "gauss"}),
        ((15, 15, 15), 70 / 15, (0.0, 0.0, 0.0), {}),
    ],
)
def test_box_grid_pieces_bitwise_as_reference(monkeypatch, shape, spacing, origin, kw) -> None:
    """Many small pieces, some crossing from x to y to z faces: still the same bits.

    The piece is made small (100 faces) so that these grids are cut into
    several dozen pieces of uneven sizes.
    """
    monkeypatch.setattr(grid, "_FACE_CHUNK", 100)
    m = sum(grid._face_counts(np.array(shape)))
    assert len(grid._chunks(m, grid._FACE_CHUNK)) > 10
    assert_identical(
        ffdem.box_grid(shape, spacing, origin, **kw), box_grid_ref(shape, spacing, origin, **kw)
    )


def test_box_grid_default_piece_bitwise_as_reference() -> None:
    """A grid of more faces than one default piece (35 × 24 × 20: 49,490 faces)."""
    shape = (35, 24, 20)
    assert sum(grid._face_counts(np.array(shape))) > 2 * grid._FACE_CHUNK
    assert_identical(ffdem.box_grid(shape, 2.0), box_grid_ref(shape, 2.0))


def test_chunks_cover_without_single_faces() -> None:
    """Pieces cover every face once, in order, none of one face unless the total is one."""
    for total in (0, 1, 2, 99, 100, 101, 199, 200, 12345):
        pieces = grid._chunks(total, 100)
        flat = np.concatenate([np.arange(a, b) for a, b in pieces])
        assert np.array_equal(flat, np.arange(total))
        if total > 1:
            assert min(b - a for a, b in pieces) >= min(total, 100)


def test_box_grid_arrays_frozen() -> None:
    """The handed-over arrays are frozen like the copies were (the system is immutable)."""
    s = ffdem.box_grid((3, 2, 2), 1.0)
    for fs in (s.contacts, s.boundary):
        for k in FaceSet.__dataclass_fields__:
            assert not getattr(fs, k).flags.writeable, k
    assert not s.contacts.pairs.flags.writeable
    assert not s.mesh_cells[0][1].flags.writeable
    for v in s.cell_sets.values():
        assert not v.flags.writeable


def test_combine_bitwise_as_einsum() -> None:
    """The quadrilateral rule's node combinations equal the einsum they replace, bit for bit.

    Random nodes over ten decades with +0 and -0 entries, and random weights
    with zeros: the sum order (from 0, node 0 first) must be einsum's.
    """
    from ffdem.geometry.faces import _combine

    rng = np.random.default_rng(7)
    for nf in (1, 2, 3, 17, 5000):
        P = rng.normal(size=(nf, 4, 3)) * 10.0 ** rng.integers(-5, 5, size=(nf, 1, 1))
        P[rng.random(P.shape) < 0.2] = 0.0
        P[rng.random(P.shape) < 0.1] = -0.0
        N = rng.normal(size=(9, 4))
        N[rng.random(N.shape) < 0.2] = 0.0
        _same(_combine(N, P), np.einsum("qn,fnd->fqd", N, P), f"{nf} faces")


@pytest.mark.parametrize(("rule", "order"), [("lobatto", None), ("gauss", None), ("gauss", 5)])
def test_build_faces_quads_bitwise_as_reference(monkeypatch, rule, order) -> None:
    """Random planar quadrilaterals (convex and not) away from the origin: the same bits
    with the new quadrilateral rule as with the old one (``grid_ref._gauss_quad_rule_ref``)."""
    from grid_ref import _gauss_quad_rule_ref

    from ffdem.geometry import faces

    rng = np.random.default_rng(11)
    nf = 300
    uv = rng.random((nf, 4, 2)) * 3.0
    ang = np.sort(rng.random((nf, 4)) * 2 * np.pi, axis=1)
    uv += np.stack([np.cos(ang), np.sin(ang)], axis=-1) * 5.0  # mostly convex, some not
    frame = np.linalg.qr(rng.normal(size=(nf, 3, 3)))[0]
    xyz = np.einsum("fkd,fed->fke", np.concatenate([uv, np.zeros((nf, 4, 1))], -1), frame)
    xyz += rng.normal(size=(nf, 1, 3)) * 1e4
    args = (np.arange(0, 4 * nf + 1, 4), xyz.reshape(-1, 3))
    new = faces.build_faces(*args, rule=rule, quad_order=order)
    monkeypatch.setattr(faces, "_gauss_quad_rule", _gauss_quad_rule_ref)
    old = faces.build_faces(*args, rule=rule, quad_order=order)
    _faces(new, old, "faces")


def test_box_grid_error_names_the_grid_face(monkeypatch) -> None:
    """A face that overflows is named by its number in the grid, not in its piece.

    Spacing 1e308: the far faces' vertices overflow to inf, and both builders
    refuse the same face with the same message (pieces of 2 faces here).
    """
    monkeypatch.setattr(grid, "_FACE_CHUNK", 2)
    with pytest.raises(ffdem.InputError) as ref:
        box_grid_ref((5, 1, 1), 1e308)
    with pytest.raises(ffdem.InputError) as new:
        ffdem.box_grid((5, 1, 1), 1e308)
    assert str(new.value) == str(ref.value)
    assert "face 1 " in str(new.value)  # the second x face: its vertices at x = 2e308


def test_face_frame_D_pieces_bitwise_as_one_pass(monkeypatch) -> None:
    """``face_frame_D`` in steps of contacts gives the bits of the one-pass formula.

    The formula is elementwise, so steps (here 7 contacts, 1,000 contacts
    with mixed stiffnesses) must not change a single bit.
    """
    from ffdem.assembly import kinematics

    rng = np.random.default_rng(5)
    n = rng.normal(size=(1000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[::10] = (0.0, 0.0, -1.0)  # axis-aligned normals: products of 0 and -0
    kn, ks = rng.uniform(1e9, 2e9, 1000), rng.uniform(0.0, 6e8, 1000)
    ks[::7] = 0.0
    ref = ks[:, None, None] * np.eye(3) + (kn - ks)[:, None, None] * (n[:, :, None] * n[:, None, :])
    monkeypatch.setattr(kinematics, "_D_CHUNK", 7)
    _same(kinematics.face_frame_D(n, kn, ks), ref, "D")


@pytest.mark.parametrize("shape", [(1, 1, 1), (4, 3, 2), (9, 7, 5)])
def test_stiffness_pattern_as_row_col_reference(shape) -> None:
    """The pattern's keys formed in place give the index arrays and slots of the old
    ``rows · n + cols`` formula (a gold reference computed here)."""
    from ffdem.assembly.pattern import StiffnessPattern

    s = ffdem.box_grid(shape, 1.0)
    n, pairs = s.n_blocks, s.contacts.pairs
    m = len(pairs)
    rows = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
    uniq, inv = np.unique(rows * n + cols, return_inverse=True)
    pat = StiffnessPattern(s)
    assert np.array_equal(pat.indices, uniq % n)
    assert np.array_equal(pat.indptr[1:], np.cumsum(np.bincount(uniq // n, minlength=n)))
    slots = np.stack([inv[pairs[:, 0]], inv[n : n + m], inv[n + m :], inv[pairs[:, 1]]], axis=1)
    assert np.array_equal(pat.slots, slots.reshape(m, 4))

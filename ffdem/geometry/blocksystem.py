"""The immutable geometry of a rigid-block assembly.

A :class:`BlockSystem` holds blocks (centroid, volume, the cells that draw
them), contact faces between pairs of blocks and boundary faces of single
blocks. It never changes after construction: state (displacements, joint
history) lives in :class:`ffdem.Model` and :class:`ffdem.Result`, and derived
data that depends only on the geometry (the stiffness sparsity pattern, the
connected components) is computed once and cached.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .faces import FaceSet, FloatArray, IntArray


@dataclass(frozen=True, eq=False)
class Contacts(FaceSet):
    """Contact faces; each is shared by two blocks.

    Attributes
    ----------
    pairs : (M, 2) int
        ``pairs[c] = (a, b)``; ``normals[c]`` points from block ``a`` to block ``b``
        (it is the outward normal of the face of ``a``).
    """

    pairs: IntArray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    @property
    def n_contacts(self) -> int:
        return self.n_faces


@dataclass(frozen=True, eq=False)
class Boundary(FaceSet):
    """Boundary faces; each belongs to one block.

    Attributes
    ----------
    blocks : (F,) int
        The block that owns each face; ``normals`` point out of that block.
    """

    blocks: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class LocalGeometry:
    """Positions relative to the model-local origin, for lever arms.

    A lever arm ``p − x`` formed from global coordinates near 1e7 m carries
    their resolution (1.9e-9 m); formed from these model-local positions it is
    the same wherever the model sits (see ``docs/geometry.md``,
    "Georeferenced coordinates"). ``global = origin + local``.

    Attributes
    ----------
    origin : (3,) float, m
    centroids : (N, 3) float, m
        Block centroids.
    contact_centroids : (M, 3) float, m
    contact_qp : (Q, 3) float, m
        Contact quadrature points.
    boundary_qp : (Qb, 3) float, m
        Boundary quadrature points.
    """

    origin: FloatArray
    centroids: FloatArray
    contact_centroids: FloatArray
    contact_qp: FloatArray
    boundary_qp: FloatArray

    def __post_init__(self) -> None:
        for a in (self.origin, self.centroids, self.contact_centroids):
            a.setflags(write=False)
        for a in (self.contact_qp, self.boundary_qp):
            a.setflags(write=False)

    def contact_second_moments(self, contacts: Contacts) -> FloatArray:
        """``∫ (p − c)(p − c)ᵀ dA`` of every contact from local positions, (M, 3, 3), m⁴."""
        d = self.contact_qp - self.contact_centroids[contacts.qp_face]
        prod = contacts.qp_weights[:, None, None] * d[:, :, None] * d[:, None, :]
        if contacts.n_faces == 0:
            return np.zeros((0, 3, 3))
        return np.add.reduceat(prod, contacts.qp_offsets[:-1], axis=0)


@dataclass(frozen=True, eq=False)
class BlockSystem:
    """Rigid blocks joined by face contacts (immutable).

    Build one with :func:`ffdem.box_grid`, :func:`ffdem.from_meshio` or
    :func:`ffdem.from_polyhedra`.

    Attributes
    ----------
    centroids : (N, 3) float, m
        Block centroids; the rotation DOFs of a block act about this point.
    volumes : (N,) float, m³
    contacts : Contacts
    boundary : Boundary
    mesh_points : (P, 3) float, m
        Vertices of the cells that draw the blocks (for output).
    mesh_cells : tuple of (str, cells)
        meshio cell blocks; concatenated in order they give blocks 0 … N-1.
        ``cells`` is a (k, nv) int array for fixed cell types; for type
        ``"polyhedron<n>"`` it is a tuple over cells of tuples of (m,) int face
        arrays (outward, counter-clockwise), the form meshio writes as VTU
        polyhedra.
    cell_data : read-only mapping of str to (N,) arrays
        Data carried over from the input mesh, usable as groups.
    cell_sets : read-only mapping of str to int arrays
        Named groups of block indices.
    contact_data : read-only mapping of str to (M,) arrays
        Per-contact data, usable as groups for ``Model.set_law``; e.g.
        ``contact_data["joint_set"]`` from :func:`ffdem.cut_blocks` (the joint
        set each contact lies on, -1 for none).
    local : LocalGeometry
        The same positions relative to a model-local origin (lever arms).
    """

    centroids: FloatArray
    volumes: FloatArray
    contacts: Contacts
    boundary: Boundary
    mesh_points: FloatArray
    mesh_cells: tuple[tuple[str, Any], ...]
    cell_data: Mapping[str, np.ndarray] = field(default_factory=dict)
    cell_sets: Mapping[str, IntArray] = field(default_factory=dict)
    contact_data: Mapping[str, np.ndarray] = field(default_factory=dict)
    local_geometry: LocalGeometry | None = None

    def __post_init__(self) -> None:
        for a in (self.centroids, self.volumes, self.mesh_points, self.contacts.pairs):
            a.setflags(write=False)
        self.boundary.blocks.setflags(write=False)
        for _, conn in self.mesh_cells:
            # Polyhedron cells are tuples of tuples of face arrays (frozen already).
            if isinstance(conn, np.ndarray):
                conn.setflags(write=False)
        for group in (self.cell_data, self.cell_sets, self.contact_data):
            for arr in group.values():
                arr.setflags(write=False)
        object.__setattr__(self, "cell_data", MappingProxyType(dict(self.cell_data)))
        object.__setattr__(self, "cell_sets", MappingProxyType(dict(self.cell_sets)))
        object.__setattr__(self, "contact_data", MappingProxyType(dict(self.contact_data)))

    @cached_property
    def local(self) -> LocalGeometry:
        """Model-local positions (given at construction, else the global ones about 0)."""
        if self.local_geometry is not None:
            return self.local_geometry
        return LocalGeometry(
            np.zeros(3),
            self.centroids,
            self.contacts.centroids,
            self.contacts.qp_points,
            self.boundary.qp_points,
        )

    @property
    def n_blocks(self) -> int:
        return int(self.centroids.shape[0])

    @property
    def n_dofs(self) -> int:
        """Six per block: ``ux uy uz rx ry rz``."""
        return 6 * self.n_blocks

    @cached_property
    def length_scale(self) -> float:
        """Diagonal of the bounding box of the mesh vertices (m); 1 if that is zero."""
        span = float(np.linalg.norm(np.ptp(self.mesh_points, axis=0)))
        return span if span > 0 else 1.0

    @cached_property
    def components(self) -> tuple[int, IntArray]:
        """Connected components of the contact graph: ``(count, label per block)``."""
        n = self.n_blocks
        p = self.contacts.pairs
        g = coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(n, n))
        count, labels = connected_components(g, directed=False)
        labels = labels.astype(np.int64)
        labels.setflags(write=False)
        return int(count), labels

    def __repr__(self) -> str:
        return (
            f"BlockSystem(n_blocks={self.n_blocks}, n_contacts={self.contacts.n_contacts}, "
            f"n_boundary_faces={self.boundary.n_faces})"
        )


def make_block_system(
    centroids: FloatArray,
    volumes: FloatArray,
    contact_faces: FaceSet,
    pairs: IntArray,
    boundary_faces: FaceSet,
    boundary_blocks: IntArray,
    mesh_points: FloatArray,
    mesh_cells: tuple[tuple[str, Any], ...],
    cell_data: dict[str, Any] | None = None,
    cell_sets: dict[str, IntArray] | None = None,
    origin: FloatArray | None = None,
    *,
    copy: bool = True,
) -> BlockSystem:
    """Assemble a :class:`BlockSystem` from its computed parts.

    With ``origin``, ``centroids`` and the faces are model-local (relative to
    ``origin``); the system stores them as :attr:`BlockSystem.local` and their
    global positions ``origin + local``. ``mesh_points`` are always global.

    Parameters
    ----------
    copy : bool
        True (default): every array is copied, so that the system freezes its
        own arrays, never the caller's. False: the caller hands its freshly
        built arrays over (float64 positions, int64 indices); they are frozen
        and kept as they are, and at a zero origin the positions are made
        global in place (``x += 0``, the same bits as ``0 + x``). This is how
        :func:`ffdem.box_grid` avoids a second copy of its quadrature (about
        1.8 GB at 10⁶ blocks).
    """
    local = None
    if origin is not None:
        o = np.array(origin, dtype=np.float64).reshape(3)
        if np.any(o):
            own = np.array if copy else np.asarray
            local = LocalGeometry(
                o,
                own(centroids, dtype=np.float64),
                own(contact_faces.centroids, dtype=np.float64),
                own(contact_faces.qp_points, dtype=np.float64),
                own(boundary_faces.qp_points, dtype=np.float64),
            )
            centroids = o + local.centroids
            contact_faces = translate_faces(contact_faces, o)
            boundary_faces = translate_faces(boundary_faces, o)
        else:
            # At a zero origin the global positions are the local ones (0 + x = x, bit for
            # bit but for -0 → +0): BlockSystem.local then views the global arrays instead
            # of a second copy (about a quarter of a box grid's bytes).
            centroids = _shifted(centroids, o, in_place=not copy)
            contact_faces = translate_faces(contact_faces, o, in_place=not copy)
            boundary_faces = translate_faces(boundary_faces, o, in_place=not copy)
    if not copy:
        for fs in (contact_faces, boundary_faces):
            for k in FaceSet.__dataclass_fields__:
                getattr(fs, k).setflags(write=False)
        return BlockSystem(
            local_geometry=local,
            centroids=np.asarray(centroids, dtype=np.float64),
            volumes=np.asarray(volumes, dtype=np.float64),
            contacts=Contacts(**_fields(contact_faces), pairs=np.asarray(pairs, dtype=np.int64)),
            boundary=Boundary(
                **_fields(boundary_faces), blocks=np.asarray(boundary_blocks, dtype=np.int64)
            ),
            mesh_points=np.asarray(mesh_points, dtype=np.float64),
            mesh_cells=tuple(
                (t, c if t.startswith("polyhedron") else np.asarray(c, dtype=np.int64))
                for t, c in mesh_cells
            ),
            cell_data=dict(cell_data or {}),
            cell_sets={k: np.asarray(v, dtype=np.int64) for k, v in (cell_sets or {}).items()},
        )
    # Everything is copied: the system freezes its arrays, never the caller's.
    contacts = Contacts(**_fields(contact_faces), pairs=np.array(pairs, dtype=np.int64))
    boundary = Boundary(**_fields(boundary_faces), blocks=np.array(boundary_blocks, dtype=np.int64))
    return BlockSystem(
        local_geometry=local,
        centroids=np.array(centroids, dtype=np.float64),
        volumes=np.array(volumes, dtype=np.float64),
        contacts=contacts,
        boundary=boundary,
        mesh_points=np.array(mesh_points, dtype=np.float64),
        mesh_cells=tuple(
            (t, c if t.startswith("polyhedron") else np.array(c, dtype=np.int64))
            for t, c in mesh_cells
        ),
        cell_data={k: np.array(v) for k, v in (cell_data or {}).items()},
        cell_sets={k: np.array(v, dtype=np.int64) for k, v in (cell_sets or {}).items()},
    )


def _shifted(a: FloatArray, origin: FloatArray, in_place: bool) -> FloatArray:
    """``a + origin``; in ``a`` itself when ``in_place`` and ``a`` is writable."""
    if in_place and a.flags.writeable and a.dtype == np.float64:
        a += origin
        return a
    return a + origin


def translate_faces(fs: FaceSet, origin: FloatArray, *, in_place: bool = False) -> FaceSet:
    """The faces moved by ``origin`` (positions only; areas, normals, weights unchanged).

    With ``in_place`` the writable position arrays of ``fs`` are moved themselves.
    """
    return FaceSet(
        vertex_offsets=fs.vertex_offsets,
        vertex_coords=_shifted(fs.vertex_coords, origin, in_place),
        areas=fs.areas,
        centroids=_shifted(fs.centroids, origin, in_place),
        normals=fs.normals,
        tangents=fs.tangents,
        bitangents=fs.bitangents,
        qp_offsets=fs.qp_offsets,
        qp_points=_shifted(fs.qp_points, origin, in_place),
        qp_weights=fs.qp_weights,
        qp_face=fs.qp_face,
    )


def _fields(f: FaceSet) -> dict[str, Any]:
    return {k: getattr(f, k) for k in FaceSet.__dataclass_fields__}

"""The immutable geometry of a rigid-block assembly.

A :class:`BlockSystem` holds blocks (centroid, volume, the cells that draw
them), contact faces between pairs of blocks and boundary faces of single
blocks. It never changes after construction: state (displacements, joint
history) lives in :class:`ffdem.Model` and :class:`ffdem.Result`, and derived
data that depends only on the geometry (the stiffness sparsity pattern, the
connected components) is computed once and cached.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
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
    def digest(self) -> str:
        """A hash of the geometry (centroids, volumes, contact pairs, normals, point weights).

        Computed once (the system is immutable). A :class:`~ffdem.analyses.result.Result`
        carries the digest of the system it was solved on, so that output can refuse
        a result of another system with the same counts.
        """
        h = hashlib.blake2b(digest_size=16)
        c = self.contacts
        for a in (self.centroids, self.volumes, c.pairs, c.normals, c.qp_weights):
            # Evenly spaced rows (at most 2¹⁶ of each array) and the shapes: a guard
            # against a result written with the wrong model, at a cost that does not
            # grow with the model (all of it took 1.3 s at 10⁶ blocks).
            rows = np.unique(np.linspace(0, len(a) - 1, min(len(a), 1 << 16)).astype(np.int64))
            arr = np.ascontiguousarray(a[rows]) if len(a) else np.asarray(a)
            h.update(str((a.dtype, a.shape)).encode())
            h.update(arr.tobytes())
        return h.hexdigest()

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

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickle the fields only, with the read-only mappings as plain dicts.

        ``MappingProxyType`` cannot be pickled, and the cached derived data
        (``local``, ``length_scale``, ``components``) is rebuilt on demand;
        :func:`_unpickle` runs ``__post_init__`` again, which restores the views.
        """
        state = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("cell_data", "cell_sets", "contact_data"):
            state[name] = dict(state[name])
        return _unpickle, (state,)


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


def _unpickle(state: dict[str, Any]) -> BlockSystem:
    """A :class:`BlockSystem` from its pickled fields, every array read-only again.

    Unpickled arrays are writable; the face sets and local positions are frozen
    here as their builders froze them, ``__post_init__`` freezes the rest.
    """
    _freeze_parts(state)
    return BlockSystem(**state)


def _freeze_parts(state: dict[str, Any]) -> None:
    """Make the face, local-geometry and polyhedron arrays of the fields read-only."""
    for part in ("contacts", "boundary"):
        for k in FaceSet.__dataclass_fields__:
            getattr(state[part], k).setflags(write=False)
    loc = state.get("local_geometry")
    if loc is not None:
        for k in LocalGeometry.__dataclass_fields__:
            getattr(loc, k).setflags(write=False)
    for _, conn in state["mesh_cells"]:
        if not isinstance(conn, np.ndarray):
            for cell in conn:
                for face in cell:
                    face.setflags(write=False)


#: The named groups of a system (str → array mappings), in the order they are stored.
GROUPS = ("cell_data", "cell_sets", "contact_data")
#: Face-set parts and the array each adds to its :class:`FaceSet` fields.
_PARTS = (("contacts", "pairs"), ("boundary", "blocks"))


def system_arrays(system: BlockSystem) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Every array of ``system`` and a JSON-able header that says what they are.

    What ``Model.save`` writes: the arrays are the system's own (values,
    dtype and shape as they are), so :func:`system_from_arrays` rebuilds the
    system bit for bit without computing any geometry again. Polyhedron
    cells (tuples of face arrays) become three flat arrays; the names of the
    groups go to the header, their arrays are stored by position (a name may
    hold any character).

    Raises
    ------
    InputError
        An array of Python objects (``cell_data`` from a mesh can hold one),
        which a file read without pickle cannot hold.
    """
    arrays: dict[str, np.ndarray] = {
        "centroids": system.centroids,
        "volumes": system.volumes,
        "mesh_points": system.mesh_points,
    }
    for part, extra in _PARTS:
        fs = getattr(system, part)
        for k in (*FaceSet.__dataclass_fields__, extra):
            arrays[f"{part}.{k}"] = getattr(fs, k)
    cells: list[list[str]] = []
    for i, (ctype, conn) in enumerate(system.mesh_cells):
        if isinstance(conn, np.ndarray):
            cells.append([ctype, "array"])
            arrays[f"mesh_cells.{i}"] = conn
            continue
        cells.append([ctype, "polyhedra"])
        faces = [np.asarray(f) for cell in conn for f in cell]
        arrays[f"mesh_cells.{i}.faces_per_cell"] = np.array([len(c) for c in conn], np.int64)
        arrays[f"mesh_cells.{i}.nodes_per_face"] = np.array([len(f) for f in faces], np.int64)
        arrays[f"mesh_cells.{i}.nodes"] = (
            np.concatenate(faces) if faces else np.zeros(0, dtype=np.int64)
        )
    header: dict[str, Any] = {"mesh_cells": cells}
    for group in GROUPS:
        mapping = getattr(system, group)
        header[group] = list(mapping)
        for j, name in enumerate(mapping):
            arrays[f"{group}.{j}"] = np.asarray(mapping[name])
    header["local"] = system.local_geometry is not None
    if system.local_geometry is not None:
        for k in LocalGeometry.__dataclass_fields__:
            arrays[f"local.{k}"] = getattr(system.local_geometry, k)
    for key, a in arrays.items():
        if a.dtype.hasobject:
            raise InputError(
                f"block system array {key} holds Python objects (dtype {a.dtype}); only "
                "numeric, boolean and string arrays can be saved"
            )
    return header, arrays


def checked_array(
    arrays: Mapping[str, np.ndarray], key: str, where: str, kinds: str, shape: tuple[Any, ...]
) -> np.ndarray:
    """``arrays[key]`` checked for dtype kind and shape (None: any length), else InputError."""
    if key not in arrays:
        raise InputError(f"{where}: the array {key!r} is missing")
    a = arrays[key]
    if a.dtype.kind not in kinds:
        raise InputError(f"{where}: {key} has dtype {a.dtype}, expected kind {kinds!r}")
    if a.ndim != len(shape) or any(
        s is not None and s != t for s, t in zip(shape, a.shape, strict=True)
    ):
        want = tuple("*" if s is None else s for s in shape)
        raise InputError(f"{where}: {key} has shape {a.shape}, expected {want}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise InputError(f"{where}: {key} holds non-finite values")
    return a


def _indices(a: np.ndarray, n: int, key: str, where: str) -> None:
    """Every entry of the index array ``a`` in [0, n), else InputError."""
    if a.size and (a.min() < 0 or a.max() >= n):
        raise InputError(f"{where}: {key} holds indices outside [0, {n})")


def _offsets(a: np.ndarray, total: int, key: str, where: str) -> None:
    """``a`` starts at 0, never decreases and ends at ``total``, else InputError."""
    if a[0] != 0 or a[-1] != total or np.any(np.diff(a) < 0):
        raise InputError(f"{where}: {key} is not a run of offsets from 0 to {total}")


def _face_set(arrays: Mapping[str, np.ndarray], part: str, where: str) -> dict[str, np.ndarray]:
    """The checked :class:`FaceSet` fields of ``part`` (``"contacts"`` or ``"boundary"``)."""
    f = checked_array(arrays, f"{part}.areas", where, "f", (None,)).shape[0]
    out = {"areas": arrays[f"{part}.areas"]}
    for k in ("centroids", "normals", "tangents", "bitangents"):
        out[k] = checked_array(arrays, f"{part}.{k}", where, "f", (f, 3))
    for k, data in (("vertex", "vertex_coords"), ("qp", "qp_points")):
        n = checked_array(arrays, f"{part}.{data}", where, "f", (None, 3)).shape[0]
        off = checked_array(arrays, f"{part}.{k}_offsets", where, "iu", (f + 1,))
        _offsets(off, n, f"{part}.{k}_offsets", where)
        out[data], out[f"{k}_offsets"] = arrays[f"{part}.{data}"], off
    q = out["qp_points"].shape[0]
    out["qp_weights"] = checked_array(arrays, f"{part}.qp_weights", where, "f", (q,))
    out["qp_face"] = checked_array(arrays, f"{part}.qp_face", where, "iu", (q,))
    _indices(out["qp_face"], f, f"{part}.qp_face", where)
    return out


def system_from_arrays(
    header: Mapping[str, Any], arrays: Mapping[str, np.ndarray], where: str
) -> BlockSystem:
    """The :class:`BlockSystem` that :func:`system_arrays` stored, checked as it is read.

    Parameters
    ----------
    header, arrays
        What :func:`system_arrays` returned (read back from a file).
    where : str
        What to name in an error (the file).

    Raises
    ------
    InputError
        A missing array, a wrong dtype or shape, non-finite positions, indices
        or offsets out of range, a malformed header.
    """
    n = checked_array(arrays, "centroids", where, "f", (None, 3)).shape[0]
    volumes = checked_array(arrays, "volumes", where, "f", (n,))
    points = checked_array(arrays, "mesh_points", where, "f", (None, 3))
    parts: dict[str, Any] = {}
    for (part, extra), cls in zip(_PARTS, (Contacts, Boundary), strict=True):
        faces = _face_set(arrays, part, where)
        nf = faces["areas"].shape[0]
        own = checked_array(
            arrays, f"{part}.{extra}", where, "iu", (nf, 2) if extra == "pairs" else (nf,)
        )
        _indices(own, n, f"{part}.{extra}", where)
        parts[part] = cls(**faces, **{extra: own})
    try:
        cells_spec = [(str(t), str(form)) for t, form in header["mesh_cells"]]
        names = {g: [str(k) for k in header[g]] for g in GROUPS}
        has_local = bool(header["local"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: malformed block system header ({exc!r})") from exc
    cells: list[tuple[str, Any]] = []
    for i, (ctype, form) in enumerate(cells_spec):
        conn: Any
        if form == "array":
            conn = nodes = checked_array(arrays, f"mesh_cells.{i}", where, "iu", (None, None))
        elif form == "polyhedra":
            per_cell = checked_array(arrays, f"mesh_cells.{i}.faces_per_cell", where, "iu", (None,))
            per_face = checked_array(arrays, f"mesh_cells.{i}.nodes_per_face", where, "iu", (None,))
            nodes = checked_array(arrays, f"mesh_cells.{i}.nodes", where, "iu", (None,))
            if per_cell.sum() != len(per_face) or per_face.sum() != len(nodes):
                raise InputError(f"{where}: polyhedron cells {i} do not add up")
            split = np.split(nodes, np.cumsum(per_face)[:-1]) if len(per_face) else []
            starts = np.r_[0, np.cumsum(per_cell)]
            conn = tuple(tuple(split[a:b]) for a, b in zip(starts[:-1], starts[1:], strict=True))
        else:
            raise InputError(f"{where}: unknown mesh cell form {form!r}")
        _indices(nodes, len(points), f"mesh_cells.{i}", where)
        cells.append((ctype, conn))
    groups = {
        g: {name: arrays[_present(arrays, f"{g}.{j}", where)] for j, name in enumerate(names[g])}
        for g in GROUPS
    }
    local = None
    if has_local:
        shapes = {
            "origin": (3,),
            "centroids": (n, 3),
            "contact_centroids": (parts["contacts"].n_faces, 3),
            "contact_qp": (len(parts["contacts"].qp_points), 3),
            "boundary_qp": (len(parts["boundary"].qp_points), 3),
        }
        local = LocalGeometry(
            **{k: checked_array(arrays, f"local.{k}", where, "f", shapes[k]) for k in shapes}
        )
    state: dict[str, Any] = {
        "centroids": arrays["centroids"],
        "volumes": volumes,
        "mesh_points": points,
        "mesh_cells": tuple(cells),
        "local_geometry": local,
        **parts,
        **groups,
    }
    _freeze_parts(state)
    return BlockSystem(**state)


def _present(arrays: Mapping[str, np.ndarray], key: str, where: str) -> str:
    """``key`` if ``arrays`` has it, else an InputError naming it."""
    if key not in arrays:
        raise InputError(f"{where}: the array {key!r} is missing")
    return key

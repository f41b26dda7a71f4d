"""Parallel VTU output: every rank writes its own blocks, rank 0 writes the ``.pvtu``.

For a distributed model (:func:`ffdem.parallel.distributed_box_grid`) no rank
holds the whole model, so no rank can write one ``.vtu`` of it. VTK's
parallel unstructured-grid format splits the output instead:

- ``<stem>_<r>.vtu`` (one *piece* per rank r, written by rank r through
  meshio): the blocks that rank r owns (not its halo), with the same block
  fields as :func:`ffdem.write_vtu` (cell data ``displacement``, ``rotation``,
  ``stress``, ``stress_zz``, ``volume``, ``fixed_dofs``, ``strain`` and
  ``recovered_stress`` with deformable blocks, point data ``displacement`` for Warp By Vector: the
  affine field of a deformable block), plus ``block_id`` (the block's index
  in the serial :func:`ffdem.box_grid`) and ``rank``;
- ``<stem>.pvtu`` (rank 0): an XML index naming the pieces and the type and
  component count of every array, written by hand (the format is a few lines,
  https://vtk.org/Wiki/VTK_XML_Formats). ParaView and ``vtkXMLPUnstructuredGridReader``
  open it as one grid.

- ``<stem>_contacts.pvtu`` and ``<stem>_points.pvtu`` with pieces
  ``<stem>_contacts_<r>.vtu`` and ``<stem>_points_<r>.vtu``: the contact faces
  and the contact quadrature points of the contacts rank r counts (each
  contact of the whole model on exactly one rank: the owner of the lower
  distributed number of its pair, ``counted_contacts``), with the fields of
  :func:`ffdem.write_vtu`'s contacts and points files (mean tractions, states
  and stick/slip/open fractions per contact; ``state``, ``traction``,
  ``normal_traction`` and ``shear_traction`` per point, re-evaluated from the
  piece's DOFs and point history as serially); ``contact_id``, ``block_a``,
  ``block_b`` and ``point_id`` are the serial model's numbers.

A replicated (serial) model is written as one piece by rank 0.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ..analyses.result import Result
from ..errors import InputError
from ..model import Model
from ..parallel import rank as env_rank
from ..parallel import size as env_size
from ..parallel.distributed import DistributedBlockSystem
from .cells import block_cells
from .fields import block_motion
from .vtu import (
    Selection,
    _contacts_mesh,
    _points_mesh,
    _write,
    check_result,
    contacts_path,
    matching_points,
    output_path,
    points_path,
)

_VTK_TYPES = {"f": "Float64", "i": "Int64", "u": "Int64", "b": "Int64"}


def piece_path(path: Path, r: int) -> Path:
    """File of rank ``r``'s piece of ``<stem>.pvtu``: ``<stem>_<r>.vtu`` beside it."""
    return path.with_name(f"{path.stem}_{r}.vtu")


def _select(mesh_cells: tuple[tuple[str, Any], ...], blocks: np.ndarray) -> list[tuple[str, Any]]:
    """The cell blocks of ``blocks`` (ascending local indices), in that order."""
    out, start = [], 0
    for cell_type, cells in mesh_cells:
        k = len(cells)
        sel = blocks[(blocks >= start) & (blocks < start + k)] - start
        if len(sel):
            picked = cells[sel] if isinstance(cells, np.ndarray) else [cells[i] for i in sel]
            out.append((cell_type, picked))
        start += k
    return out


def _piece(model: Model, result: Result | None, blocks: np.ndarray, ids: np.ndarray) -> Any:
    """meshio Mesh of the ``blocks`` (local indices), with ``ids`` as ``block_id``."""
    import meshio

    system = model.system
    cells = block_cells(system.mesh_points, _select(system.mesh_cells, blocks))
    sizes = [len(c) for _, c in cells.cells]
    local = blocks[cells.point_block]  # local block of every written point
    r = env_rank()
    cell_data: dict[str, np.ndarray] = {
        "block_id": ids.astype(np.int64),
        "rank": np.full(len(blocks), r, dtype=np.int64),
        "volume": system.volumes[blocks].astype(np.float64),
        "fixed_dofs": model.constrained[blocks].sum(axis=1).astype(np.int64),
    }
    point_data: dict[str, np.ndarray] = {"block_id": ids[cells.point_block].astype(np.int64)}
    if result is not None:
        cell_data["displacement"] = result.displacement[blocks]
        cell_data["rotation"] = result.rotation[blocks]
        cell_data["stress"] = result.stress[blocks].reshape(-1, 9)
        cell_data["stress_zz"] = result.stress[blocks, 2, 2]
        if result.strain is not None:  # deformable blocks: their strain, as write_vtu
            cell_data["strain"] = result.strain[blocks].reshape(-1, 9)
            if result.recovered_stress is not None:  # and the face-traction read-out
                cell_data["recovered_stress"] = result.recovered_stress[blocks].reshape(-1, 9)
        point_data["displacement"] = block_motion(result, system.centroids, local, cells.points)
    split = np.cumsum(sizes)[:-1]
    return meshio.Mesh(
        points=cells.points,
        cells=cells.cells,
        point_data=point_data,
        cell_data={k: list(np.split(np.asarray(v), split)) for k, v in cell_data.items()},
    )


def _array_tags(data: dict[str, Any], split: bool) -> str:
    lines = []
    for name, arr in data.items():
        a = np.concatenate(arr) if split else np.asarray(arr)
        comps = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
        kind = _VTK_TYPES[a.dtype.kind]
        lines.append(
            f'      <PDataArray type="{kind}" Name={quoteattr(name)} NumberOfComponents="{comps}"/>'
        )
    return "\n".join(lines)


def _index(tags: tuple[str, str], pieces: list[Path]) -> str:
    """The ``.pvtu`` XML naming ``pieces``, with the (point, cell) array ``tags``."""
    src = "\n".join(f"    <Piece Source={quoteattr(p.name)}/>" for p in pieces)
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PUnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n'
        '  <PUnstructuredGrid GhostLevel="0">\n'
        f"    <PPointData>\n{tags[0]}\n    </PPointData>\n"
        f"    <PCellData>\n{tags[1]}\n    </PCellData>\n"
        '    <PPoints>\n      <PDataArray type="Float64" NumberOfComponents="3"/>\n'
        "    </PPoints>\n"
        f"{src}\n  </PUnstructuredGrid>\n</VTKFile>\n"
    )


def write_pvtu(path: str | os.PathLike[str], model: Model, result: Result | None = None) -> Path:
    """Write the blocks as a parallel VTU: one piece per rank and a ``.pvtu`` index (collective).

    Parameters
    ----------
    path : str or path-like
        The index file (``.pvtu`` is appended when missing); piece r goes to
        ``<stem>_<r>.vtu`` beside it (:func:`piece_path`).
    model : Model
        On a distributed model, this rank's piece: it writes its owned blocks.
        On a replicated model, rank 0 writes all blocks as the one piece.
    result : Result, optional
        This rank's :func:`ffdem.solve` result of ``model``.

    Returns
    -------
    Path
        The blocks' ``.pvtu`` file (on every rank; only rank 0 writes it). The
        contacts' and points' indexes lie beside it (:func:`~.vtu.contacts_path`,
        :func:`~.vtu.points_path` of it).

    Raises
    ------
    InputError
        A bad path, or ``result`` not of ``model``.
    """
    out = output_path(path, suffix=".pvtu")
    check_result(model, result)
    system = model.system
    if isinstance(system, DistributedBlockSystem):
        r, p = system.rank, system.size
        blocks = np.flatnonzero(system.owned)
        ids = np.asarray(system.serial_ids)[blocks]
        sel = Selection(np.flatnonzero(system.counted_contacts), system.serial_contacts,
                        system.serial_ids, system.serial_points)  # fmt: skip
    else:
        r, p = env_rank(), 1
        blocks = np.arange(system.n_blocks)
        ids = blocks
        whole = Selection.whole(model)
        sel = Selection(whole.contacts, whole.contact_ids, whole.block_ids,
                        np.arange(len(system.contacts.qp_weights)))  # fmt: skip
        if r != 0:
            return out
    if p > 1 and env_size() != p:
        raise InputError(f"the model was cut for {p} ranks; run it on {p} (now {env_size()})")
    points = None if result is None else matching_points(model, result)
    meshes = [
        (out, _piece(model, result, blocks, ids)),
        (contacts_path(out), _contacts_mesh(model, result, points, sel)),
        (points_path(out), _points_mesh(model, result, points, sel)),
    ]
    for index, mesh in meshes:
        _write(piece_path(index, r), mesh)
        # Every piece lists its arrays; a rank with no contacts has none, so the
        # index takes them from the first piece that has any.
        tags = _gather_tags(mesh, p)
        if r == 0:
            index.write_text(_index(tags, [piece_path(index, k) for k in range(p)]))
    return out


def _gather_tags(mesh: Any, size: int) -> tuple[str, str]:
    """The (point, cell) array tags of the first non-empty piece of all ranks (collective)."""
    mine = (_array_tags(mesh.point_data, False), _array_tags(mesh.cell_data, True))
    if size == 1:
        return mine
    from mpi4py import MPI

    every = MPI.COMM_WORLD.allgather(mine)
    return next((t for t in every if t[0] or t[1]), mine)

"""VTU output for ParaView, through meshio.

Blocks are written as their cells with cell data (displacement, rotation,
stress, volume). Contacts go to a companion file ``<stem>_contacts.vtu`` as
polygons with their mean tractions, state and block pair.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..analyses.result import Result
from ..model import Model


def contacts_path(path: str | os.PathLike[str]) -> Path:
    """Companion file of ``path`` for the contacts."""
    p = Path(path)
    return p.with_name(p.stem + "_contacts" + p.suffix)


def _split(values: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    return list(np.split(values, np.cumsum(sizes)[:-1]))


def write_vtu(
    path: str | os.PathLike[str], model: Model, result: Result | None = None
) -> tuple[Path, Path]:
    """Write blocks (and, next to them, contacts) as VTU files.

    Parameters
    ----------
    path : path-like
        File for the blocks (``.vtu`` is appended when missing); the contacts
        go to ``<stem>_contacts.vtu``.
    model : Model
    result : Result, optional
        Adds the fields of a solve.

    Returns
    -------
    (Path, Path)
        The blocks file and the contacts file.

    Notes
    -----
    Under MPI (``mpiexec -n P``) only rank 0 writes; the other ranks return the
    same paths without touching the files, so one script runs on any P.
    """
    import meshio

    from ..parallel import is_root

    out = Path(path)
    if out.suffix != ".vtu":
        out = out.with_name(out.name + ".vtu")
    if not is_root():
        return out, contacts_path(out)

    system = model.system
    sizes = [len(c) for _, c in system.mesh_cells]
    cell_data: dict[str, Any] = {
        "block_id": np.arange(system.n_blocks),
        "volume": system.volumes,
        "fixed_dofs": model.constrained.sum(axis=1),
    }
    if result is not None:
        cell_data["displacement"] = result.displacement
        cell_data["rotation"] = result.rotation
        cell_data["stress"] = result.stress.reshape(-1, 9)
        cell_data["stress_zz"] = result.stress[:, 2, 2]
    for name, arr in system.cell_data.items():
        if np.asarray(arr).dtype.kind in "biuf":
            cell_data.setdefault(name, np.asarray(arr))
    mesh = meshio.Mesh(
        points=system.mesh_points,
        cells=[(t, c) for t, c in system.mesh_cells],
        cell_data={k: _split(np.asarray(v), sizes) for k, v in cell_data.items()},
    )
    meshio.write(out, mesh, file_format="vtu")

    c = system.contacts
    counts = np.diff(c.vertex_offsets)
    cells = []
    order = []
    for nv in np.unique(counts):
        ids = np.flatnonzero(counts == nv)
        conn = c.vertex_offsets[ids][:, None] + np.arange(nv)
        ctype = {3: "triangle", 4: "quad"}.get(int(nv), "polygon")
        cells.append((ctype, conn))
        order.append(ids)
    perm = np.concatenate(order) if order else np.zeros(0, dtype=np.int64)
    csizes = [len(o) for o in order]
    cdata: dict[str, Any] = {
        "contact_id": perm,
        "block_a": c.pairs[perm, 0],
        "block_b": c.pairs[perm, 1],
        "area": c.areas[perm],
        "normal": c.normals[perm],
        "law": model.law_index[perm],
    }
    if result is not None:
        cdata["normal_stress"] = result.contact_normal_stress[perm]
        cdata["shear_stress"] = result.contact_shear_stress[perm]
        cdata["state"] = result.contact_state[perm]
    cmesh = meshio.Mesh(
        points=np.asarray(c.vertex_coords),
        cells=cells,
        cell_data={k: _split(np.asarray(v), csizes) for k, v in cdata.items()},
    )
    cout = contacts_path(out)
    meshio.write(cout, cmesh, file_format="vtu")
    return out, cout

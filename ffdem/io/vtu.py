"""VTU output for ParaView, through meshio (docs/output.md).

Three VTK XML unstructured-grid files per call:

- ``<stem>.vtu``: the blocks, each cell with its own copy of its vertices
  (:mod:`ffdem.io.cells`), point data ``displacement = u + θ × (x − x_c)`` so
  that **Warp By Vector** shows blocks translating *and* rotating, and one
  value per block as cell data; a deformable block's vertices get its affine
  field ``u + θ × (x − x_c) + ε (x − x_c)``, so they show it strained too
  (:func:`~ffdem.io.fields.block_motion`);
- ``<stem>_contacts.vtu``: one polygon per contact face, point data with the
  mean motion of the two faces (so the contacts warp with the blocks), cell
  data with mean tractions, state and the stick/slip/open fractions;
- ``<stem>_points.vtu``: the contact quadrature points as vertex cells, with
  the state and traction of every point;
- ``<stem>_bolts.vtu``, for a model with bolts (``Model.add_bolt``): a line
  cell per bolt and a vertex cell per spring, with their forces and states
  (:mod:`ffdem.io.bolts`).

A model with water (``Model.set_water``) adds ``pressure`` and
``water_table`` to the contacts (face means) and the points, and with a
result the ``effective_normal_*`` (what the springs carry and the joint law
sees) and ``total_normal_*`` (effective minus pressure) stresses and
tractions.

Every motion at a point (vertices, contact vertices, contact points, and the
jump across a contact) is the same field, :func:`~ffdem.io.fields.block_motion`.

Field names are plain (``displacement``, ``normal_stress``); every file lists
the unit of each of its fields in an XML comment at its top (``name: unit``),
and docs/output.md has the same table.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..analyses.checkpoint import check_writable
from ..analyses.common import contact_states
from ..analyses.result import Result
from ..assembly.water import mean_pressure, water_table
from ..errors import InputError
from ..geometry.faces import IntArray, ranges
from ..model import Model
from .bolts import UNITS as BOLT_UNITS
from .bolts import bolts_mesh, bolts_path, spring_fields
from .cells import block_cells
from .fields import MATCH_TOL, PointResults, block_motion, point_results

#: Unit of every field written, by name (point and cell data alike).
UNITS: dict[str, str] = {
    "block_id": "1",
    "volume": "m^3",
    "fixed_dofs": "1",
    "displacement": "m",
    "rotation": "rad",
    "stress": "Pa (tension positive)",
    "stress_zz": "Pa (tension positive)",
    "strain": "1 (tensor components, extension positive)",
    "recovered_stress": "Pa (tension positive)",
    "contact_id": "1",
    "block_a": "1",
    "block_b": "1",
    "area": "m^2",
    "normal": "1",
    "law": "1",
    "normal_stress": "Pa (tension positive)",
    "shear_stress": "Pa",
    "state": "0 stick, 1 slip, 2 open",
    "stick_fraction": "1 (of the face area)",
    "slip_fraction": "1 (of the face area)",
    "open_fraction": "1 (of the face area)",
    "jump": "m (block_b minus block_a)",
    "weight": "m^2",
    "traction": "Pa (on block_a, global frame)",
    "normal_traction": "Pa (tension positive)",
    "shear_traction": "Pa",
    "pressure": "Pa (pore water pressure, >= 0)",
    "water_table": "m (piezometric level z + p / gamma_w; NaN where dry)",
    "effective_normal_stress": "Pa (tension positive; what the joint law sees)",
    "total_normal_stress": "Pa (tension positive; effective minus pressure)",
    "effective_normal_traction": "Pa (tension positive; what the joint law sees)",
    "total_normal_traction": "Pa (tension positive; effective minus pressure)",
    **BOLT_UNITS,
}


def contacts_path(path: str | os.PathLike[str]) -> Path:
    """Companion file of ``path`` for the contacts."""
    p = Path(path)
    return p.with_name(p.stem + "_contacts" + p.suffix)


def points_path(path: str | os.PathLike[str]) -> Path:
    """Companion file of ``path`` for the contact quadrature points."""
    p = Path(path)
    return p.with_name(p.stem + "_points" + p.suffix)


def output_path(path: Any, name: str = "path", suffix: str = ".vtu") -> Path:
    """``path`` as a ``suffix`` file that can be written, or :class:`InputError` naming ``name``.

    ``suffix`` is appended when missing (``.vtu``, ``.pvd``, ``.pvtu``). The
    directory must exist and take a new file: that is tried
    (:func:`~ffdem.analyses.checkpoint.check_writable`), because the mode bits
    say nothing for root and nothing about a folder like ``/proc``.
    """
    if not isinstance(path, str | os.PathLike):
        raise InputError(f"{name} must be a str or path-like, got {type(path).__name__}")
    out = Path(path)
    if out.suffix != suffix:
        out = out.with_name(out.name + suffix)
    if out.is_dir() or Path(path).is_dir():
        raise InputError(f"{name} {str(path)!r} is a directory; give a file name")
    parent = out.parent
    if not parent.is_dir():
        what = "does not exist" if not parent.exists() else "is not a directory"
        raise InputError(f"{name} {str(path)!r}: its directory {str(parent)!r} {what}")
    check_writable(parent, f"{name} {str(path)!r}")
    return out


def check_result(model: Any, result: Any, name: str = "result") -> None:
    """:class:`InputError` unless ``model`` is a Model and ``result`` (if given) one of its."""
    if not isinstance(model, Model):
        raise InputError(f"model must be an ffdem.Model, got {type(model).__name__}")
    if result is None:
        return
    if not isinstance(result, Result):
        raise InputError(f"{name} must be an ffdem.Result or None, got {type(result).__name__}")
    n, m = model.system.n_blocks, model.system.contacts.n_contacts
    got = (len(result.displacement), len(result.contact_normal_stress))
    if got != (n, m):
        raise InputError(
            f"{name} belongs to another model: it has {got[0]} blocks and {got[1]} contacts, "
            f"the model {n} and {m}"
        )


def _check_layout(model: Model, result: Result, name: str) -> None:
    """:class:`InputError` unless the contact points and strains of ``result`` fit ``model``."""
    system = model.system
    q = len(system.contacts.qp_weights)
    history = result.point_history
    for what, arr in [
        ("point_state", result.point_state),
        ("point_history", None if history is None else history.failed),
    ]:
        if arr is not None and len(arr) != q:
            raise InputError(
                f"{name} belongs to another model: its {what} has {len(arr)} contact points, "
                f"the model {q}"
            )
    shape = (system.n_blocks, 3, 3)
    if result.strain is not None and np.shape(result.strain) != shape:
        raise InputError(
            f"{name} belongs to another model: its strain has shape "
            f"{np.shape(result.strain)}, the model {shape}"
        )
    # finish() makes every contact's state the worst of its points' (OPEN > SLIP > STICK).
    if result.point_state is not None and not np.array_equal(
        contact_states(system, result.point_state), result.contact_state
    ):
        raise InputError(
            f"{name} belongs to another model: its contact states are not the worst of its "
            "point states on this model's contact faces"
        )


def check_serial(model: Model) -> None:
    """:class:`InputError` for one rank's piece of a distributed model (no rank has it all)."""
    if getattr(model.system, "size", 1) > 1:  # a DistributedBlockSystem
        raise InputError(
            "this model is distributed: no rank holds all its blocks; write it with "
            "ffdem.write_pvtu (one piece per rank)"
        )


def matching_points(model: Model, result: Result, name: str = "result") -> PointResults:
    """The point results of ``result`` on ``model``, once it is checked to be one of its.

    A result of another model with the same block and contact counts is
    caught where it can be told for sure: its contact points (count, and
    contact states that are the worst of its point states on this model's
    faces), its strains, and, for a linear solve of a model that is elastic
    now, its contact stresses, which its DOFs must give again on this
    model's joints (:func:`~ffdem.io.fields.point_results`). A nonlinear result whose
    DOFs give other contact stresses is legal (a stage solved before
    ``set_law``) but suspicious: a ``UserWarning``, and no point tractions.

    Raises
    ------
    InputError
        ``result`` does not belong to ``model``.
    """
    _check_layout(model, result, name)
    digest = getattr(result, "system_digest", None)
    if digest is not None and digest != model.system.digest:
        raise InputError(
            f"{name} does not belong to this model: it was solved on another block system "
            "(its geometry digest differs); write it with the model it was solved on"
        )
    points = point_results(model, result)
    if result.kind_dofs is not None or points.mismatch is None or points.mismatch <= MATCH_TOL:
        return points  # other block kinds: their kinematics are not re-evaluated here
    msg = (
        f"{name} does not belong to this model: on this model's joints its DOFs give "
        f"contact stresses {points.mismatch:.3g} (of the largest) away from its own; a "
        "result of another model with the same block and contact counts (other geometry "
        "or joint laws)?"
    )
    linear = result.point_history is None and result.reactions is not None
    if model.is_elastic and linear and not model.has_initial_stress:
        raise InputError(msg + " Write it with the model it was solved on")
    warnings.warn(msg + " Its point tractions are not written", UserWarning, stacklevel=3)
    return points


def write_vtu(
    path: str | os.PathLike[str], model: Model, result: Result | None = None
) -> tuple[Path, Path]:
    """Write blocks, contacts and contact points as VTU files for ParaView.

    Parameters
    ----------
    path : str or path-like
        File for the blocks (``.vtu`` is appended when missing). The contacts go
        to ``<stem>_contacts.vtu`` (:func:`contacts_path`) and the contact
        quadrature points to ``<stem>_points.vtu`` (:func:`points_path`).
    model : Model
    result : Result, optional
        Adds the fields of a solve of ``model``.

    A model with bolts also gets ``<stem>_bolts.vtu``
    (:func:`~ffdem.io.bolts.bolts_path`): the bolts as line cells and their
    springs as vertex cells, with axial and shear forces and states.

    Returns
    -------
    (Path, Path)
        The blocks file and the contacts file.

    Raises
    ------
    InputError
        ``path`` is not a str or path-like, is a directory or lies in a
        directory that does not exist or takes no new file (tried before
        anything is computed); ``model`` is not a Model; ``result`` is not a
        Result of this model (:func:`matching_points`).

    Notes
    -----
    Under MPI (``mpiexec -n P``) only rank 0 writes; the other ranks return the
    same paths without touching the files, so one script runs on any P.
    """
    from ..parallel import is_root

    out = output_path(path)
    check_result(model, result)
    check_serial(model)
    points = None if result is None else matching_points(model, result)
    if model.bolts:
        spring_fields(model, result)  # a result of other bolts fails here, before any file
    if not is_root():
        return out, contacts_path(out)
    write_checked(out, model, result, points)
    return out, contacts_path(out)


def write_checked(
    out: Path, model: Model, result: Result | None, points: PointResults | None
) -> None:
    """The three files of :func:`write_vtu` for a checked path, model and result."""
    _write(out, _blocks_mesh(model, result))
    _write(contacts_path(out), _contacts_mesh(model, result, points))
    _write(points_path(out), _points_mesh(model, result, points))
    if model.bolts:
        _write(bolts_path(out), bolts_mesh(model, result))


def _split(values: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    return list(np.split(values, np.cumsum(sizes)[:-1]))


def _blocks_mesh(model: Model, result: Result | None) -> Any:
    import meshio

    system = model.system
    cells = block_cells(system.mesh_points, system.mesh_cells)
    sizes = [len(c) for _, c in cells.cells]
    cell_data: dict[str, Any] = {
        "block_id": np.arange(system.n_blocks),
        "volume": system.volumes,
        "fixed_dofs": model.constrained.sum(axis=1),
    }
    point_data: dict[str, Any] = {"block_id": cells.point_block}
    if result is not None:
        cell_data["displacement"] = result.displacement
        cell_data["rotation"] = result.rotation
        cell_data["stress"] = result.stress.reshape(-1, 9)
        cell_data["stress_zz"] = result.stress[:, 2, 2]
        if result.strain is not None:  # a model with deformable blocks (0 for rigid ones)
            cell_data["strain"] = result.strain.reshape(-1, 9)
            if result.recovered_stress is not None:
                # the face-traction read-out, the better stress of a strain gradient
                # on brick grids (docs/theory.md §13); raw C:ε stays in "stress"
                cell_data["recovered_stress"] = result.recovered_stress.reshape(-1, 9)
        point_data["displacement"] = block_motion(
            result, system.centroids, cells.point_block, cells.points
        )
    for name, arr in system.cell_data.items():
        if np.asarray(arr).dtype.kind in "biuf":
            cell_data.setdefault(name, np.asarray(arr))
    return meshio.Mesh(
        points=cells.points,
        cells=cells.cells,
        point_data=point_data,
        cell_data={k: _split(np.asarray(v), sizes) for k, v in cell_data.items()},
    )


@dataclass(frozen=True)
class Selection:
    """Which contacts and points to write, and the numbers to write them under.

    The serial writer writes all of them under their own numbers (``None``);
    a piece of a distributed model (:mod:`.pvtu`) the contacts its rank counts,
    under the serial model's numbers.

    Attributes
    ----------
    contacts : (k,) int
        Contacts to write (local indices); their points are written too.
    contact_ids, block_ids, point_ids : (M,), (N,), (Q,) int
        The number written for every local contact, block and point.
    """

    contacts: IntArray
    contact_ids: IntArray
    block_ids: IntArray
    point_ids: IntArray | None = None

    @classmethod
    def whole(cls, model: Model) -> Selection:
        s = model.system
        m = s.contacts.n_contacts
        return cls(np.arange(m), np.arange(m), np.arange(s.n_blocks))


def _contacts_mesh(
    model: Model, result: Result | None, pr: PointResults | None, sel: Selection | None = None
) -> Any:
    import meshio

    system = model.system
    c = system.contacts
    sel = Selection.whole(model) if sel is None else sel
    g_all = np.asarray(sel.contacts, dtype=np.int64)
    if len(g_all) == 0:  # a valid, empty file: nothing to colour, nothing to fail on
        return meshio.Mesh(points=np.zeros((0, 3)), cells=[])
    counts = np.diff(c.vertex_offsets)[g_all]
    points = np.asarray(c.vertex_coords)[ranges(c.vertex_offsets, g_all)]
    offsets = np.r_[0, np.cumsum(counts)]
    cells = []
    order = []
    for nv in np.unique(counts):
        ids = np.flatnonzero(counts == nv)
        conn = offsets[ids][:, None] + np.arange(nv)
        ctype = {3: "triangle", 4: "quad"}.get(int(nv), "polygon")
        cells.append((ctype, conn))
        order.append(ids)
    perm = g_all[np.concatenate(order)]  # the written contacts, cell by cell
    csizes = [len(o) for o in order]
    cdata: dict[str, Any] = {
        "contact_id": sel.contact_ids[perm],
        "block_a": sel.block_ids[c.pairs[perm, 0]],
        "block_b": sel.block_ids[c.pairs[perm, 1]],
        "area": c.areas[perm],
        "normal": c.normals[perm],
        "law": model.law_index[perm],
    }
    face = np.repeat(g_all, counts)  # the contact of every written vertex
    pdata: dict[str, Any] = {"contact_id": sel.contact_ids[face]}
    if result is not None:
        cdata["normal_stress"] = result.contact_normal_stress[perm]
        cdata["shear_stress"] = result.contact_shear_stress[perm]
        cdata["state"] = result.contact_state[perm]
        state = None if pr is None else pr.state
        if state is not None:
            w = np.asarray(c.qp_weights)
            face_w = np.bincount(c.qp_face, w, c.n_contacts)  # = areas, to rounding
            for value, label in enumerate(("stick", "slip", "open")):
                area = np.bincount(c.qp_face, w * (state == value), c.n_contacts)
                cdata[f"{label}_fraction"] = (area / face_w)[perm]
        ua = block_motion(result, system.centroids, c.pairs[face, 0], points)
        ub = block_motion(result, system.centroids, c.pairs[face, 1], points)
        pdata["displacement"] = 0.5 * (ua + ub)
        pdata["jump"] = ub - ua
    cdata.update({k: v[perm] for k, v in _water_contacts(model, result).items()})
    return meshio.Mesh(
        points=points,
        cells=cells,
        point_data=pdata,
        cell_data={k: _split(np.asarray(v), csizes) for k, v in cdata.items()},
    )


def _points_mesh(
    model: Model, result: Result | None, pr: PointResults | None, sel: Selection | None = None
) -> Any:
    import meshio

    system = model.system
    c = system.contacts
    sel = Selection.whole(model) if sel is None else sel
    idx = ranges(c.qp_offsets, np.asarray(sel.contacts, dtype=np.int64))  # the points written
    q = len(idx)
    if q == 0:
        return meshio.Mesh(points=np.zeros((0, 3)), cells=[])
    points = np.asarray(c.qp_points)[idx]
    face = np.asarray(c.qp_face)[idx]
    pdata: dict[str, Any] = {"contact_id": sel.contact_ids[face],
                             "weight": np.asarray(c.qp_weights)[idx]}  # fmt: skip
    if sel.point_ids is not None:
        pdata["point_id"] = sel.point_ids[idx]
    if result is not None:
        ua = block_motion(result, system.centroids, c.pairs[face, 0], points)
        ub = block_motion(result, system.centroids, c.pairs[face, 1], points)
        pdata["displacement"] = 0.5 * (ua + ub)
        pdata["jump"] = ub - ua
        if pr is not None and pr.state is not None:
            pdata["state"] = pr.state[idx]
        if pr is not None and pr.traction is not None:
            n = c.normals[face]
            t = pr.traction[idx]
            sn = np.einsum("qd,qd->q", t, n)
            pdata["traction"] = t
            pdata["normal_traction"] = sn
            pdata["shear_traction"] = np.linalg.norm(t - sn[:, None] * n, axis=1)
    water = model.water
    if water is not None:
        p = np.asarray(water.contact_pressure)[idx]
        pdata["pressure"] = p
        pdata["water_table"] = water_table(p, np.asarray(water.contact_unit_weight)[idx],
                                           points[:, 2])  # fmt: skip
        if "normal_traction" in pdata:
            pdata["effective_normal_traction"] = pdata["normal_traction"]
            pdata["total_normal_traction"] = pdata["normal_traction"] - p
    return meshio.Mesh(points=points, cells=[("vertex", np.arange(q)[:, None])], point_data=pdata)


def _water_contacts(model: Model, result: Result | None) -> dict[str, np.ndarray]:
    """Per-contact water fields (M,): mean pressure, mean piezometric level, the stresses."""
    water = model.water
    if water is None:
        return {}
    c = model.system.contacts
    p_mean = mean_pressure(water, model.system)
    head = water_table(water.contact_pressure, water.contact_unit_weight, c.qp_points[:, 2])
    wet = np.isfinite(head)
    w = c.qp_weights * wet
    area = np.bincount(c.qp_face, w, c.n_contacts)
    level = np.bincount(c.qp_face, np.where(wet, head, 0.0) * w, c.n_contacts)
    out = {
        "pressure": p_mean,
        "water_table": np.where(area > 0, level / np.where(area > 0, area, 1.0), np.nan),
    }
    if result is not None:
        out["effective_normal_stress"] = np.asarray(result.contact_normal_stress)
        out["total_normal_stress"] = out["effective_normal_stress"] - p_mean
    return out


def _units_comment(names: list[str]) -> str:
    """An XML comment with the unit of every field, one ``name: unit`` per line."""
    lines = "\n".join(f"  {n}: {UNITS[n]}" for n in names if n in UNITS)
    return f"<!--units (SI)\n{lines}\n-->\n"


def _write(path: Path, mesh: Any) -> None:
    """meshio's VTU writer, plus the units of the mesh's fields in an XML comment.

    A comment, not a ``FieldData`` string array: meshio's own reader refuses
    VTK string arrays, and the files must read back with meshio as well as VTK.
    """
    import meshio

    meshio.write(path, mesh, file_format="vtu")
    names = sorted(set(mesh.point_data) | set(mesh.cell_data))
    text = path.read_text()
    tag = "<UnstructuredGrid>\n"
    if names and tag in text:  # meshio writes base64 inline: inserting text is safe
        path.write_text(text.replace(tag, _units_comment(names) + tag, 1))

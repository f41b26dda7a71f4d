"""The bolts of a model as a VTU file: ``<stem>_bolts.vtu`` beside :func:`~ffdem.io.write_vtu`'s.

One line cell per bolt (``start`` to ``end``) and one vertex cell per spring
(a grouted bolt's joint crossings; an end-anchored bolt's spring sits at its
midpoint), so that ParaView can colour the bolts by their forces and show
where they cross the joints. Cell data: ``bolt_id``, ``bolt_kind`` (0
grouted, 1 end-anchored), ``capacity`` (T_y) and, with a result, the
springs' ``axial_force`` (tension positive), ``shear_force``, ``bolt_state``
(bit flags: 1 shear at capacity, 2 axial at capacity), ``yielded`` and, for a
limit result, ``at_capacity``; a line cell carries the values of its spring
of largest |axial force| and the union of its springs' states. Point data:
``displacement``, the motion of the blocks that hold the points (a spring's
point: the mean of its two blocks').
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..analyses.result import Result
from ..assembly.bolts import bolt_springs, path_of
from ..errors import InputError
from ..model import Model
from .fields import block_motion

#: Units of the bolt fields.
UNITS = {
    "bolt_id": "1",
    "bolt_kind": "0 grouted, 1 end-anchored",
    "capacity": "N (tensile yield force T_y)",
    "axial_force": "N (tension positive)",
    "shear_force": "N",
    "bolt_state": "bit flags: 1 shear at capacity, 2 axial at capacity",
    "yielded": "1 (reached a capacity at a committed state)",
    "at_capacity": "1 (limit analysis: a force at its capacity)",
}
_SPRING_FIELDS = ("axial_force", "shear_force", "state", "yielded", "at_capacity")


def bolts_path(path: str | os.PathLike[str]) -> Path:
    """Companion file of ``path`` for the bolts."""
    p = Path(path)
    return p.with_name(p.stem + "_bolts" + p.suffix)


def spring_fields(model: Model, result: Result | None) -> dict[str, np.ndarray]:
    """The per-spring arrays of ``result.info["bolts"]`` (empty without a result or bolts).

    Raises
    ------
    InputError
        The result's springs are not this model's (another count or other blocks).
    """
    info = None if result is None else result.info.get("bolts")
    if not isinstance(info, dict):
        return {}
    springs = bolt_springs(model.system, model.bolts)
    blocks = np.asarray(info.get("blocks", np.zeros((0, 2))))
    if blocks.shape != (springs.n_springs, 2) or not np.array_equal(
        blocks, np.stack([springs.a, springs.b], axis=1)
    ):
        raise InputError(
            f"result's bolts do not belong to this model: it has {len(blocks)} bolt springs "
            f"({blocks.shape}), the model {springs.n_springs}"
        )
    return {k: np.asarray(info[k]) for k in _SPRING_FIELDS if k in info}


def bolts_mesh(model: Model, result: Result | None) -> Any:
    """The meshio mesh of the bolts (see the module notes)."""
    import meshio

    system = model.system
    springs = bolt_springs(system, model.bolts)
    nb, ns = len(model.bolts), springs.n_springs
    ends = np.array([[b.start, b.end] for b in model.bolts], dtype=float).reshape(-1, 3)
    mid = 0.5 * (springs.pa + springs.pb)
    points = np.concatenate([ends, mid])
    line_data: dict[str, np.ndarray] = {
        "bolt_id": np.arange(nb),
        "bolt_kind": np.array([b.kind == "end_anchored" for b in model.bolts], dtype=np.int64),
        "capacity": np.array([b.tension for b in model.bolts]),
    }
    vert_data: dict[str, np.ndarray] = {
        "bolt_id": springs.bolt,
        "bolt_kind": line_data["bolt_kind"][springs.bolt],
        "capacity": springs.law.tension,
    }
    fields = spring_fields(model, result)
    for key, val in fields.items():
        name = "bolt_state" if key == "state" else key
        vert_data[name] = val.astype(float) if val.dtype == bool else val
        line_data[name] = _per_bolt(key, val, fields.get("axial_force"), springs.bolt, nb)
    point_data: dict[str, np.ndarray] = {}
    if result is not None:
        paths = [path_of(system, b) for b in model.bolts]
        end_blocks = np.array([[p.blocks[0], p.blocks[-1]] for p in paths], dtype=np.int64)
        end_blocks = end_blocks.ravel()
        u_end = block_motion(result, system.centroids, end_blocks, ends)
        ua = block_motion(result, system.centroids, springs.a, mid)
        ub = block_motion(result, system.centroids, springs.b, mid)
        point_data["displacement"] = np.concatenate([u_end, 0.5 * (ua + ub)])
    cells = [
        ("line", np.arange(2 * nb).reshape(nb, 2)),
        ("vertex", 2 * nb + np.arange(ns)[:, None]),
    ]
    names = sorted(set(line_data) | set(vert_data))
    return meshio.Mesh(
        points=points,
        cells=cells,
        point_data=point_data,
        cell_data={k: [line_data[k], vert_data[k]] for k in names},
    )


def _per_bolt(
    key: str, val: np.ndarray, axial: np.ndarray | None, bolt: np.ndarray, nb: int
) -> np.ndarray:
    """A line cell's value: the union of states, else that of its spring of largest |N|."""
    if key in ("state", "yielded", "at_capacity"):
        flags = np.zeros(nb, dtype=np.int64)
        np.bitwise_or.at(flags, bolt, val.astype(np.int64))
        return flags.astype(float) if key != "state" else flags
    ref = np.abs(axial) if axial is not None else np.abs(val)
    out = np.zeros(nb)
    for i in range(nb):
        mine = np.flatnonzero(bolt == i)
        if len(mine):
            out[i] = val[mine[np.argmax(ref[mine])]]
    return out


__all__ = ["UNITS", "bolts_mesh", "bolts_path", "spring_fields"]

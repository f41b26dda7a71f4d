"""ParaView time series: a ``.pvd`` collection over the steps of a solve (docs/output.md).

:func:`write_pvd` writes every Result with :func:`~ffdem.io.vtu.write_vtu`
into ``<stem>_steps/`` and three collections next to ``path`` that list them
with their time: ``<stem>.pvd`` (blocks), ``<stem>_contacts.pvd`` and
``<stem>_points.pvd``. Opening a ``.pvd`` in ParaView gives one dataset with
the time slider over the steps; the time is the load factor λ unless
``times`` is given.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..analyses.result import Result
from ..errors import InputError
from ..model import Model
from .vtu import check_result, contacts_path, output_path, points_path, write_vtu


def _times(results: Sequence[Result], times: Sequence[float] | None) -> list[float]:
    if times is None:
        t = [float(r.load_factor) for r in results]
        name = "the results' load factors"
    else:
        t = [float(x) for x in np.asarray(times, dtype=float).ravel()]
        name = "times"
        if len(t) != len(results):
            raise InputError(f"times has {len(t)} values for {len(results)} results")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(
            f"{name} must be finite and increasing, got {t}; pass times= (for staged "
            "solves, each ending at λ = 1, e.g. times=range(len(results)))"
        )
    return t


def _collection(path: Path, entries: list[tuple[float, Path]]) -> None:
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for t, f in entries:
        rel = os.path.relpath(f, path.parent)
        lines.append(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(rel)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.write_text("\n".join(lines))


def write_pvd(
    path: str | os.PathLike[str],
    model: Model,
    results: Sequence[Result],
    times: Sequence[float] | None = None,
) -> tuple[Path, Path]:
    """Write a ParaView time series over ``results``.

    Parameters
    ----------
    path : str or path-like
        The blocks collection (``.pvd`` is appended when missing). The step
        files go to ``<stem>_steps/step_0000.vtu`` … (with their ``_contacts``
        and ``_points`` companions); the contacts and points collections to
        ``<stem>_contacts.pvd`` and ``<stem>_points.pvd``.
    model : Model
    results : sequence of Result
        The states to show, in order, all of ``model``: for example the
        ``results`` of a :class:`~ffdem.io.StepRecorder` passed as the Newton
        ``callback``, or the results of staged solves.
    times : sequence of float, optional
        The time of each result (default: its ``load_factor``); must increase.

    Returns
    -------
    (Path, Path)
        The blocks and the contacts collections.

    Raises
    ------
    InputError
        A bad path, an empty ``results``, a result of another model, or times
        that do not increase.
    """
    from ..parallel import is_root

    out = output_path(path, suffix=".pvd")
    if isinstance(results, Result) or not isinstance(results, Sequence) or not results:
        raise InputError("results must be a non-empty sequence of ffdem.Result")
    for i, r in enumerate(results):
        check_result(model, r, name=f"results[{i}]")
    t = _times(results, times)
    if not is_root():
        return out, contacts_path(out)
    folder = out.with_name(out.stem + "_steps")
    folder.mkdir(exist_ok=True)
    blocks, contacts, points = [], [], []
    for i, (r, ti) in enumerate(zip(results, t, strict=True)):
        b, c = write_vtu(folder / f"step_{i:04d}.vtu", model, r)
        blocks.append((ti, b))
        contacts.append((ti, c))
        points.append((ti, points_path(b)))
    _collection(out, blocks)
    _collection(contacts_path(out), contacts)
    _collection(points_path(out), points)
    return out, contacts_path(out)

"""ParaView time series: a ``.pvd`` collection over the steps of a solve (docs/output.md).

:func:`write_pvd` writes every Result as :func:`~ffdem.io.vtu.write_vtu` does
into ``<stem>_steps/`` and three collections next to ``path`` that list them
with their time: ``<stem>.pvd`` (blocks), ``<stem>_contacts.pvd`` and
``<stem>_points.pvd``. Opening a ``.pvd`` in ParaView gives one dataset with
the time slider over the steps; the time is the load factor λ unless
``times`` is given.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..analyses.checkpoint import check_writable
from ..analyses.result import Result
from ..errors import InputError
from ..model import Model
from .vtu import (
    check_result,
    check_serial,
    contacts_path,
    matching_points,
    output_path,
    points_path,
    write_checked,
)

#: A step file of a series: ``step_0007.vtu`` and its ``_contacts`` / ``_points``.
STEP_FILE = re.compile(r"step_(\d{4,})(_contacts|_points)?\.vtu")


def step_name(i: int) -> str:
    """Stem of the files of step ``i`` in the ``<stem>_steps`` folder."""
    return f"step_{i:04d}"


def _steps_folder(out: Path) -> Path:
    """``<stem>_steps`` beside ``out``, checked (a folder that takes files, or absent)."""
    folder = out.with_name(out.stem + "_steps")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"path {str(out)!r}: its step folder {str(folder)!r} is a file")
    if folder.is_dir():
        check_writable(folder, f"path {str(out)!r}")
    return folder


def _remove_stale(folder: Path, n: int) -> list[Path]:
    """Remove the step files of an earlier, longer series (steps ``n`` and above).

    Only names that this module writes are touched (``step_<i>.vtu`` and its
    companions, ``i`` as :func:`step_name` spells it): other files in the
    folder are the user's.
    """
    removed = []
    for f in folder.iterdir():
        m = STEP_FILE.fullmatch(f.name)
        if m is None or not f.is_file():
            continue
        i = int(m.group(1))
        if i >= n and m.group(1) == step_name(i)[len("step_") :]:
            f.unlink()
            removed.append(f)
    return removed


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


def _models(model: Model | Sequence[Model], n: int) -> list[Model]:
    """``model`` for each of ``n`` results: one model for all, or one per result (stages)."""
    if isinstance(model, Model):
        return [model] * n
    if isinstance(model, Sequence) and not isinstance(model, (str, bytes)):
        if len(model) != n:
            raise InputError(f"model is a sequence of {len(model)} models for {n} results")
        return list(model)
    return [model] * n  # check_result names what it is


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
    model: Model | Sequence[Model],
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
    model : Model or sequence of Model
        The model of the results, or one model per result: a construction
        sequence (``model.excavate``) shows each stage's results with the
        stage's model, so excavated blocks leave the series (their
        ``original_block_id`` cell field follows the blocks across stages).
    results : sequence of Result
        The states to show, in order, each of its model: for example the
        ``results`` of a :class:`~ffdem.io.StepRecorder` passed as the Newton
        ``callback``, the results of staged solves, or the ``steps`` of the
        stages of an excavation one after the other.
    times : sequence of float, optional
        The time of each result (default: its ``load_factor``); must increase.

    Returns
    -------
    (Path, Path)
        The blocks and the contacts collections.

    Raises
    ------
    InputError
        A bad path (checked as for :func:`~ffdem.write_vtu`, before any file
        is written), an empty ``results``, a result of another model, or
        times that do not increase.

    Notes
    -----
    Writing a shorter series to the same ``path`` removes the step files of
    the longer one that the new collections no longer list (only the
    ``step_<i>`` files this function names; anything else in
    ``<stem>_steps/`` is left alone), so the folder holds exactly the series.
    """
    from ..parallel import is_root

    out = output_path(path, suffix=".pvd")
    if isinstance(results, Result) or not isinstance(results, Sequence) or not results:
        raise InputError("results must be a non-empty sequence of ffdem.Result")
    models = _models(model, len(results))
    for i, r in enumerate(results):
        check_result(models[i], r, name=f"results[{i}]")
        check_serial(models[i])
    t = _times(results, times)
    folder = _steps_folder(out)
    # Every result is checked to be of its model before any file is written.
    points = [matching_points(models[i], r, name=f"results[{i}]") for i, r in enumerate(results)]
    if not is_root():
        return out, contacts_path(out)
    folder.mkdir(exist_ok=True)
    blocks, contacts, pts = [], [], []
    for i, (r, ti) in enumerate(zip(results, t, strict=True)):
        b = folder / f"{step_name(i)}.vtu"
        write_checked(b, models[i], r, points[i])
        blocks.append((ti, b))
        contacts.append((ti, contacts_path(b)))
        pts.append((ti, points_path(b)))
    _collection(out, blocks)
    _collection(contacts_path(out), contacts)
    _collection(points_path(out), pts)
    _remove_stale(folder, len(results))
    return out, contacts_path(out)

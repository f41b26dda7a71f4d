"""Checkpoints of an incremental Newton solve: atomic writes, validated reads.

A checkpoint is a ``.npz`` file written after every converged load step
(``solve(..., checkpoint=path)``) and read by ``solve(..., resume=path)``
(docs/reliability.md). What it promises:

- **atomic**: it is written to a temporary file in the same folder, flushed to
  disk and renamed over the old one, so a process killed at any instant leaves
  either the previous checkpoint or the new one, never a torn file;
- **the run goes on as if never interrupted**: it holds the converged state
  (λ, DOFs, point history) and the step control as the *next* step will use
  it (Δλ after its growth, the certified-collapse bound), so a resumed run
  takes the same steps as the uninterrupted one (tests/analyses/test_checkpoint.py);
- **it belongs to its model**: it carries :data:`FORMAT_VERSION` and a
  fingerprint of the model in four parts (geometry, laws, supports, loads);
  reading it checks the version, each part, every shape, that the DOFs and
  history are finite, that 0 ≤ λ ≤ 1, 0 < Δλ ≤ 1 and the step count is a
  non-negative integer, and raises :class:`~ffdem.errors.InputError` naming
  what does not match. A file that is not a checkpoint (empty, truncated,
  random bytes, missing keys) is an InputError too.

:func:`check_path` checks a ``checkpoint=`` path before the first step: an
existing folder in which a file can really be created (:func:`check_writable`
tries it), the path itself not a folder.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import npz
from ..errors import InputError
from ..laws.bolt_law import BoltHistory
from ..model import Model

#: Version of the file layout; a file of another version is refused.
FORMAT_VERSION = 2
#: The parts of the model fingerprint, in the order they are reported.
PARTS = ("geometry", "laws", "supports", "loads")
_KEYS = ("version", "lam", "dofs", "failed", "plastic", "dlam", "step", "lowest_certified",
         *(f"fp_{p}" for p in PARTS))  # fmt: skip
#: Keys a checkpoint may lack (the previous converged state, for the secant predictor).
_OPTIONAL = ("prev_lam", "prev_dofs")
#: The bolt springs' history (:class:`~ffdem.laws.bolt_law.BoltHistory`), in a
#: checkpoint of a model with bolts.
_BOLTS = ("bolt_axial", "bolt_shear", "bolt_yielded")


@dataclass(frozen=True)
class Checkpoint:
    """The state a checkpoint holds.

    Attributes
    ----------
    lam : float
        Load factor of the converged state.
    dofs : (6N,) float
        Block DOFs (m, rad).
    failed : (Q,) bool
    plastic : (Q, 3) float, m
        Point history (:class:`~ffdem.laws.constitutive.History`).
    dlam : float
        Δλ the next step starts with (after the growth of an easy step).
    step : int
        Converged steps so far.
    lowest_certified : float
        Smallest λ at which a collapse was certified (inf: none).
    prev_lam : float
        Load factor of the converged state before this one (NaN: none).
    prev_dofs : (6N,) float or None
        Its DOFs: with them the resumed run's first step starts from the same
        secant prediction as the uninterrupted run (:func:`~.newton._secant`).
        A file without them (written before they were kept) resumes with a
        plain start.
    bolts : BoltHistory or None
        The bolt springs' history, for a model with bolts.
    """

    lam: float
    dofs: np.ndarray
    failed: np.ndarray
    plastic: np.ndarray
    dlam: float
    step: int
    lowest_certified: float = np.inf
    prev_lam: float = np.nan
    prev_dofs: np.ndarray | None = None
    bolts: BoltHistory | None = None


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if isinstance(a, str):
            h.update(a.encode())
        else:
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
    return h.hexdigest()


def fingerprint(
    model: Model, loads: np.ndarray, extra: tuple[np.ndarray, ...] = ()
) -> dict[str, str]:
    """SHA-256 of each part of the model a checkpoint belongs to.

    Parameters
    ----------
    model : Model
    loads : (N, 6) float
        The loads the solve applies (after balancing a floating model).
    extra : arrays
        More load data (the starting loads and DOFs of a staged solve).
    """
    s = model.system
    c = s.contacts
    geometry = (s.centroids, s.volumes, c.pairs, c.areas, c.normals, c.qp_offsets,
                c.qp_weights, s.local.contact_qp)  # fmt: skip
    supports = (model.constrained, model.prescribed, model.prescribed_values)
    return digests(geometry, (model.law_index, *laws_of(model)), supports,
                   (loads, model.load_dyads, model.load_couples, *extra))  # fmt: skip


def laws_of(model: Model) -> tuple[Any, ...]:
    """What the ``laws`` part of the fingerprint hashes after the per-contact law index:
    the laws' text, and the bolts' where there are any."""
    bolts = [repr(model.bolts)] if model.bolts else []  # no bolts: the digest of before
    return (repr([repr(law) for law in model.laws]), *bolts)


def digests(
    geometry: tuple[Any, ...],
    laws: tuple[Any, ...],
    supports: tuple[Any, ...],
    loads: tuple[Any, ...],
) -> dict[str, str]:
    """The four parts of a fingerprint from the arrays (and strings) each one hashes.

    A distributed model (:mod:`ffdem.analyses.petsc.checkpoint_distributed`)
    gathers the same arrays in the serial numbering and hashes them here, so
    that it fingerprints as the serial model does.
    """
    return {
        "geometry": _digest(*geometry),
        "laws": _digest(*laws),
        "supports": _digest(*supports),
        "loads": _digest(*loads),
    }


def check_writable(folder: Path, what: str) -> None:
    """:class:`InputError` naming ``what`` unless a file can be created in ``folder``.

    Creates and removes an empty temporary file there: ``os.access`` answers
    True for root whatever the folder (CI runs as root), and a folder such as
    ``/proc`` refuses new files although its mode bits do not say so, so only
    trying tells. The message names the folder and the system's reason.
    """
    try:
        fd, probe = tempfile.mkstemp(prefix=".ffdem-probe-", suffix=".tmp", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(
            f"{what}: cannot create a file in the directory {str(folder)!r} ({reason}); "
            "give a path in a writable directory"
        ) from exc
    os.close(fd)
    Path(probe).unlink(missing_ok=True)


def check_path(path: Any) -> Path:
    """The checkpoint path, checked before any step is taken.

    Raises
    ------
    InputError
        Not a path, a folder, in a folder that does not exist (or is a file),
        or in a folder where no file can be created (tried, not read off the
        mode bits: :func:`check_writable`).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"checkpoint must be a file path, got {path!r}")
    p = Path(path)
    if p.is_dir():
        raise InputError(f"checkpoint {p} is a directory; give a file path")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise InputError(f"checkpoint {p}: its parent {parent} is a file, not a directory")
    if not parent.is_dir():
        raise InputError(f"checkpoint {p}: the directory {parent} does not exist")
    check_writable(parent, f"checkpoint {p}")
    return p


def save(path: Path, cp: Checkpoint, fp: dict[str, str]) -> None:
    """Write ``cp`` atomically (temporary file, fsync, rename over ``path``)."""
    prev: dict[str, Any] = {}
    if cp.prev_dofs is not None:
        prev = {"prev_lam": cp.prev_lam, "prev_dofs": cp.prev_dofs}
    if cp.bolts is not None:
        b = cp.bolts
        prev |= {"bolt_axial": b.axial, "bolt_shear": b.shear, "bolt_yielded": b.yielded}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(
                f,
                version=FORMAT_VERSION,
                lam=cp.lam,
                dofs=cp.dofs,
                failed=cp.failed,
                plastic=cp.plastic,
                dlam=cp.dlam,
                step=cp.step,
                lowest_certified=cp.lowest_certified,
                **prev,
                **{f"fp_{k}": np.str_(v) for k, v in fp.items()},
            )
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)  # atomic: a kill never leaves a torn checkpoint
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


#: Largest element a checkpoint array may have, bytes: a float is 8, a
#: fingerprint (64 hexadecimal characters as numpy unicode) 256.
_MAX_ITEMSIZE = 1024


def _headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
    """Shape and dtype of every array of the ``.npz`` at ``path``, from the headers alone
    (:func:`ffdem.npz.headers`: no array is allocated before its size is checked)."""
    return {k: (shape, dtype) for k, (shape, dtype, _) in npz.headers(path).items()}


def _check_sizes(
    path: Path,
    headers: dict[str, tuple[tuple[int, ...], np.dtype[Any]]],
    shapes: dict[str, tuple[int, ...]],
) -> None:
    """:class:`InputError` unless every array listed in ``shapes`` has that shape in its header."""
    for k, (shape, dtype) in headers.items():
        if k not in shapes:
            continue  # never read
        if dtype.hasobject or dtype.itemsize > _MAX_ITEMSIZE:
            raise InputError(f"resume: {path} is not an ffdem checkpoint: {k} has dtype {dtype}")
        if shape != shapes[k]:
            raise InputError(
                f"resume: {path} is not a checkpoint of this model: {k} has shape {shape}, "
                f"expected {shapes[k]}"
            )


#: Keys read first: a file of another version or model is named as such
#: before the sizes of its arrays are compared with this model's.
_HEAD = ("version", *(f"fp_{p}" for p in PARTS))


def _read(
    path: Path, shapes: dict[str, tuple[int, ...]], fp: dict[str, str]
) -> dict[str, np.ndarray]:
    """The arrays of the checkpoint at ``path``, checked to be of the model ``fp``.

    The version and fingerprint come first (:func:`_belongs`); then the size
    of every array, from its header, against ``shapes``; only then is any
    array read.
    """
    if not path.is_file():
        raise InputError(f"resume: checkpoint {path} does not exist or is not a file")
    try:
        headers = _headers(path)
        missing = [k for k in _KEYS if k not in headers]
        if missing:
            raise InputError(f"resume: {path} is not an ffdem checkpoint (missing {missing})")
        _check_sizes(path, headers, {k: shapes[k] for k in _HEAD})
        with np.load(path, allow_pickle=False) as data:
            _belongs(path, {k: np.asarray(data[k]) for k in _HEAD}, fp)
            _check_sizes(path, headers, shapes)
            keys = (*_KEYS, *_OPTIONAL, *_BOLTS)
            return {k: np.asarray(data[k]) for k in keys if k in data.files}
    except InputError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise InputError(
            f"resume: cannot read checkpoint {path} (empty, truncated or not a checkpoint: "
            f"{type(exc).__name__}: {exc})"
        ) from exc


def _belongs(p: Path, head: dict[str, np.ndarray], fp: dict[str, str]) -> None:
    """:class:`InputError` for a file of another format version or another model."""
    version = head["version"]
    if version.dtype.kind not in "iu" or int(version) != FORMAT_VERSION:
        raise InputError(f"resume: {p} has format version {version!r}; this ffdem reads "
                         f"version {FORMAT_VERSION}")  # fmt: skip
    differ = [k for k in PARTS if str(head[f"fp_{k}"]) != fp[k]]
    if differ:
        raise InputError(f"resume: checkpoint {p} belongs to a different model: its "
                         f"{', '.join(differ)} differ from this model's")  # fmt: skip


def load(
    path: Any, fp: dict[str, str], n_dofs: int, n_points: int, n_springs: int = 0
) -> Checkpoint:
    """Read and validate a checkpoint for the model whose fingerprint is ``fp``.

    ``n_springs``: the model's bolt springs, whose history the file must hold.

    Raises
    ------
    InputError
        The file is unreadable or not a checkpoint, of another format version,
        of another model (naming the parts that differ, or the first array
        whose size, read from its header before any array is read, is not
        this model's), or its values are out of range (naming them).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"resume must be a file path, got {path!r}")
    p = Path(path)
    shapes: dict[str, tuple[int, ...]] = {k: () for k in (*_KEYS, *_OPTIONAL)}
    shapes |= {"dofs": (n_dofs,), "failed": (n_points,), "plastic": (n_points, 3),
               "prev_dofs": (n_dofs,), "bolt_axial": (n_springs,),
               "bolt_shear": (n_springs, 3), "bolt_yielded": (n_springs,)}  # fmt: skip
    d = _read(p, shapes, fp)
    for k in ("lam", "dlam", "step", "lowest_certified"):
        if d[k].shape != () or d[k].dtype.kind not in "iuf":
            raise InputError(f"resume: {p}: {k} must be a number, got {d[k]!r}")
    if d["failed"].dtype != bool:
        raise InputError(f"resume: {p}: failed must be boolean, got {d['failed'].dtype}")
    for k in ("dofs", "plastic"):
        if d[k].dtype.kind != "f" or not np.all(np.isfinite(d[k])):
            raise InputError(f"resume: {p}: {k} holds non-finite or non-float values")
    lam, dlam, step = float(d["lam"]), float(d["dlam"]), d["step"]
    if not (0.0 <= lam <= 1.0):
        raise InputError(f"resume: {p}: load factor lam = {lam!r} is outside [0, 1]")
    if not (0.0 < dlam <= 1.0):
        raise InputError(f"resume: {p}: step size dlam = {dlam!r} is outside (0, 1]")
    if step.dtype.kind not in "iu" or int(step) < 0:
        raise InputError(f"resume: {p}: step count {step!r} is not a non-negative integer")
    low = float(d["lowest_certified"])
    if np.isnan(low) or low <= lam:
        raise InputError(f"resume: {p}: lowest_certified = {low!r} must exceed lam = {lam!r}")
    prev_lam, prev_dofs = _previous(p, d, n_dofs, lam)
    return Checkpoint(lam, d["dofs"].astype(float), d["failed"], d["plastic"], dlam, int(step),
                      low, prev_lam, prev_dofs, _bolts(p, d, n_springs))  # fmt: skip


def _bolts(p: Path, d: dict[str, np.ndarray], n_springs: int) -> BoltHistory | None:
    """The bolt springs' history of a checkpoint, validated; None for a model without bolts."""
    if not n_springs:
        if any(k in d for k in _BOLTS):
            raise InputError(f"resume: {p} holds bolt springs; this model has none")
        return None
    missing = [k for k in _BOLTS if k not in d]
    if missing:
        raise InputError(f"resume: {p} lacks the history of this model's bolts ({missing})")
    ax, sh, yd = (d[k] for k in _BOLTS)
    if ax.dtype.kind != "f" or sh.dtype.kind != "f" or yd.dtype != bool:
        raise InputError(f"resume: {p}: the bolt history has the wrong types")
    if not (np.all(np.isfinite(ax)) and np.all(np.isfinite(sh))):
        raise InputError(f"resume: {p}: the bolt history holds non-finite values")
    return BoltHistory(ax.astype(float), sh.astype(float), yd)


def _previous(
    p: Path, d: dict[str, np.ndarray], n_dofs: int, lam: float
) -> tuple[float, np.ndarray | None]:
    """The previous converged state of a checkpoint, validated; (NaN, None) when absent."""
    if "prev_dofs" not in d and "prev_lam" not in d:
        return np.nan, None
    if "prev_dofs" not in d or "prev_lam" not in d:
        raise InputError(f"resume: {p}: prev_lam and prev_dofs must come together")
    prev, pl = d["prev_dofs"], d["prev_lam"]
    if prev.shape != (n_dofs,) or prev.dtype.kind != "f" or not np.all(np.isfinite(prev)):
        raise InputError(f"resume: {p}: prev_dofs must be {n_dofs} finite floats")
    if pl.shape != () or pl.dtype.kind not in "iuf" or not (0.0 <= float(pl) < lam):
        raise InputError(f"resume: {p}: prev_lam = {pl!r} must lie in [0, lam = {lam!r})")
    return float(pl), prev.astype(float)


__all__ = [
    "FORMAT_VERSION",
    "PARTS",
    "Checkpoint",
    "check_path",
    "check_writable",
    "digests",
    "fingerprint",
    "laws_of",
    "load",
    "save",
]

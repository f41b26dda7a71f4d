"""Checkpoints of a distributed Newton solve, in the serial numbering (docs/petsc.md).

A checkpoint of a distributed model is the file a serial solve of the same
model writes (:mod:`ffdem.analyses.checkpoint`: the same keys, format
version and fingerprint), so it can be resumed on any number of ranks, or
serially, whatever the partition it was written on:

- **writing** (:func:`save`): every rank sends its owned blocks' DOFs, by
  their serial block numbers (``serial_ids``), and the history of the contact
  points it owns, by their serial point numbers (``serial_points``), to rank
  0; a point is owned by the rank owning the lower-numbered block of its
  contact, the rule by which the potential counts it once. Rank 0 checks that
  every block and every point came exactly once and writes the file
  atomically (temporary file, fsync, rename), as serially.
- **reading** (:func:`load`): rank 0 reads and validates the file against the
  model's fingerprint and the whole model's sizes; then every rank receives
  the DOFs of its local blocks (owned and halo) and the history of all its
  local points, so a contact shared by two ranks starts with the same history
  on both.
- **fingerprint** (:func:`fingerprint`): the arrays the serial fingerprint
  hashes (geometry, laws, supports, loads) are gathered on rank 0 in the
  serial numbering and hashed there (:func:`ffdem.analyses.checkpoint.digests`).
  A piece of :func:`ffdem.parallel.distribute_system` holds bit-for-bit copies
  of the serial arrays, so its model fingerprints as the serial model does. A
  piece of :func:`ffdem.parallel.distributed_box_grid` computes its own
  geometry, which can differ from the serial grid's in the last bit where the
  spacing or origin is not exact in binary (e.g. 0.3 m); its fingerprint then
  differs with the partition, and a resume on another partition is refused
  ("geometry differ"), never run on mismatched data.

Every step is collective; an error found on rank 0 (a bad path, a file of
another model, a failed write) is raised on every rank, so no rank is left
waiting in a collective call.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError
from ...parallel.distributed import DistributedBlockSystem
from .. import checkpoint
from ..checkpoint import Checkpoint


def _owner_points(system: DistributedBlockSystem) -> tuple[np.ndarray, np.ndarray]:
    """(M,) bool: the local contacts this rank counts (``counted_contacts``); (Q,): their points."""
    contacts = system.counted_contacts
    return contacts, contacts[system.contacts.qp_face]


class _Serial:
    """Gathers a piece's arrays on rank 0 in the serial numbering (collective calls).

    Each gather returns a :class:`_Gathered` on rank 0 (None elsewhere), which
    :meth:`_Gathered.array` assembles; it is checked there, inside the work
    that :func:`_everywhere` runs on rank 0, so a bad cover is an error raised
    on every rank, not a rank 0 that leaves the others waiting.
    """

    def __init__(self, mpi: Any, system: DistributedBlockSystem) -> None:
        self.mpi, self.system = mpi, system
        self.own = system.owned_blocks
        self.mine, self.pts = _owner_points(system)
        self.n_contacts = int(mpi.allreduce(int(np.sum(self.mine))))

    def blocks(self, a: Any) -> _Gathered | None:
        """Rows of the owned blocks of a per-block array (n_local, ...)."""
        s = self.system
        return self._gather(s.serial_ids[self.own], np.asarray(a)[self.own], s.n_global, "blocks")

    def dofs(self, a: np.ndarray) -> _Gathered | None:
        """A (6 n_local,) DOF vector: its owned blocks' rows, flat again once assembled."""
        return self.blocks(np.asarray(a).reshape(self.system.n_blocks, 6))

    def contacts(self, a: Any) -> _Gathered | None:
        ids = self.system.serial_contacts[self.mine]
        return self._gather(ids, np.asarray(a)[self.mine], self.n_contacts, "contacts")

    def points(self, a: Any) -> _Gathered | None:
        s = self.system
        ids = s.serial_points[self.pts]
        return self._gather(ids, np.asarray(a)[self.pts], s.n_serial_points, "points")

    def _gather(self, ids: np.ndarray, values: np.ndarray, n: int, what: str) -> _Gathered | None:
        got = self.mpi.gather((np.asarray(ids, dtype=np.int64), values), root=0)
        return None if got is None else _Gathered(got, n, what, values.shape[1:], values.dtype)


class _Gathered:
    """The pieces of one array on rank 0; :meth:`array` puts them in the serial order."""

    def __init__(self, got: list[Any], n: int, what: str, tail: Any, dtype: Any) -> None:
        self.got, self.n, self.what, self.tail, self.dtype = got, n, what, tail, dtype

    def array(self, flat: bool = False) -> np.ndarray:
        """(n, ...) array; RuntimeError unless every index came exactly once."""
        idx = np.concatenate([i for i, _ in self.got])
        count = np.bincount(idx, minlength=self.n) if len(idx) else np.zeros(self.n, np.int64)
        if len(count) != self.n or not np.all(count == 1):
            raise RuntimeError(f"checkpoint: the ranks' {self.what} do not cover the model once")
        out = np.empty((self.n, *self.tail), dtype=self.dtype)
        out[idx] = np.concatenate([v for _, v in self.got])
        return out.ravel() if flat else out


def _at0(a: _Gathered | None) -> _Gathered:
    """A gathered array, on rank 0 (where :func:`_everywhere` runs its work)."""
    assert a is not None
    return a


def _everywhere(mpi: Any, fn: Any, error: type[Exception] = InputError) -> Any:
    """``fn()`` on rank 0, its value broadcast; its exception raised on every rank.

    Rank 0 re-raises its own exception; the others raise ``error`` with its text.
    """
    value, failure = None, None
    if mpi.Get_rank() == 0:
        try:
            value = fn()
        except Exception as exc:  # spread to every rank below, then re-raised here
            failure = exc
    text = mpi.bcast(None if failure is None else f"{failure}", root=0)
    if failure is not None:
        raise failure
    if text is not None:
        raise error(text)
    return mpi.bcast(value, root=0)


def check_path(mpi: Any, path: Any) -> Path:
    """The ``checkpoint=`` path, checked on rank 0 (the only writer) for every rank."""
    return Path(_everywhere(mpi, lambda: str(checkpoint.check_path(path))))


def fingerprint(problem: Any) -> dict[str, str]:
    """The serial model's fingerprint, from the ranks' pieces (collective; module notes)."""
    system: DistributedBlockSystem = problem.system
    model = problem.setup.model
    g = _Serial(problem.c.mpi, system)
    c = system.contacts
    geometry = (g.blocks(system.centroids), g.blocks(system.volumes),
                g.contacts(system.serial_ids[c.pairs]), g.contacts(c.areas),
                g.contacts(c.normals), g.contacts(np.diff(c.qp_offsets)),
                g.points(c.qp_weights), g.points(system.local.contact_qp))  # fmt: skip
    law_index = g.contacts(model.law_index)
    supports = (g.blocks(model.constrained), g.blocks(model.prescribed),
                g.blocks(model.prescribed_values))  # fmt: skip
    loads = (g.dofs(problem.F), g.blocks(model.load_dyads), g.blocks(model.load_couples),
             g.dofs(problem.F0), g.dofs(problem.start_q0))  # fmt: skip

    def digest() -> dict[str, str]:
        geo = [_at0(a).array() for a in geometry]
        offsets = np.zeros(g.n_contacts + 1, dtype=c.qp_offsets.dtype)
        np.cumsum(geo[5], out=offsets[1:])
        geo[5] = offsets  # the serial qp_offsets, from the points of each contact
        return checkpoint.digests(
            tuple(geo),
            (_at0(law_index).array(), *checkpoint.laws_of(model)),
            tuple(_at0(a).array() for a in supports),
            tuple(_at0(a).array(flat=k > 2) for k, a in enumerate(loads)),  # F0, q0 flat
        )

    return _everywhere(problem.c.mpi, digest, RuntimeError)


def save(problem: Any, path: Path, cp: Checkpoint, fp: dict[str, str]) -> None:
    """Gather ``cp`` (this rank's local arrays) in the serial numbering; rank 0 writes it."""
    g = _Serial(problem.c.mpi, problem.system)
    dofs, failed, plastic = g.dofs(cp.dofs), g.points(cp.failed), g.points(cp.plastic)
    prev = None if cp.prev_dofs is None else g.dofs(cp.prev_dofs)

    def write() -> None:
        whole = Checkpoint(cp.lam, _at0(dofs).array(flat=True), _at0(failed).array(),
                           _at0(plastic).array(),
                           cp.dlam, cp.step, cp.lowest_certified, cp.prev_lam,
                           None if prev is None else prev.array(flat=True))  # fmt: skip
        checkpoint.save(path, whole, fp)

    _everywhere(problem.c.mpi, write, OSError)


def load(problem: Any, path: Any, fp: dict[str, str]) -> Checkpoint:
    """The checkpoint at ``path`` (validated on rank 0), scattered to this rank's piece."""
    system: DistributedBlockSystem = problem.system
    mpi = problem.c.mpi
    whole: list[Checkpoint] = []

    def read() -> tuple[float, float, int, float, float]:
        whole.append(checkpoint.load(path, fp, 6 * system.n_global, system.n_serial_points))
        w = whole[0]
        return w.lam, w.dlam, w.step, w.lowest_certified, w.prev_lam

    lam, dlam, step, low, prev_lam = _everywhere(mpi, read)
    wanted = mpi.gather((system.serial_ids, system.serial_points), root=0)
    parts = None
    if whole:
        w = whole[0]
        parts = []
        for ids, pids in wanted:
            rows = (6 * ids[:, None] + np.arange(6)).ravel()
            prev = None if w.prev_dofs is None else w.prev_dofs[rows]
            parts.append((w.dofs[rows], w.failed[pids], w.plastic[pids], prev))
    dofs, failed, plastic, prev = mpi.scatter(parts, root=0)
    return Checkpoint(lam, dofs, failed, plastic, dlam, step, low, prev_lam, prev)


__all__ = ["check_path", "fingerprint", "load", "save"]

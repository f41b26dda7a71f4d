"""Histories of named quantities over load steps and construction stages (3DEC's ``history``).

A :class:`Monitor` is told what to follow (a block's displacement or
rotation, a bolt's axial force, the unbalanced-force ratio, the load factor),
then fed the results of one solve after another: the ``result.steps`` of a
solve with ``keep_steps=True`` (every converged step), or single results.
Each record carries its stage's name, so a sequence in-situ → heading →
bench reads as one history. Blocks are followed by their number in the first
model of a sequence: an excavation renumbers the blocks it keeps, and the
stage's ``system.cell_data["original_block_id"]`` maps them back.

``ffdem.plot.history(monitor)`` draws every quantity against the step count,
the stages marked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..model import Model, dof_columns
from .result import Result

#: The quantities a monitor can follow (:meth:`Monitor.add`).
KINDS = ("displacement", "bolt_force", "unbalanced", "load_factor")


@dataclass(frozen=True)
class Quantity:
    """One followed quantity: its name, kind and what it is read from."""

    name: str
    kind: str
    block: int = -1  # in the first model's numbering
    column: int = -1  # DOF column (0–5: ux … rz)
    bolt: int = -1


@dataclass
class Monitor:
    """A history of named quantities over converged steps and stages.

    Attributes
    ----------
    quantities : list of Quantity
        What is followed, in the order added.
    records : list of dict
        One per recorded step: ``stage``, ``step`` (running count over every
        stage), ``load_factor`` and every quantity's value by name (NaN where
        it does not exist at that step: a bolt not yet installed, a block
        excavated).
    """

    quantities: list[Quantity] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)

    def add(self, name: str, kind: str, *, block: int = -1, dof: str = "uz",
            bolt: int = -1) -> Monitor:  # fmt: skip
        """Follow a quantity; returns the monitor (calls chain).

        Parameters
        ----------
        name : str
            Its label (unique).
        kind : {"displacement", "bolt_force", "unbalanced", "load_factor"}
            A block's DOF ``dof`` (``"ux"`` … ``"rz"``, m or rad); bolt ``bolt``'s
            largest axial force over its springs (N, tension positive); the
            step's unbalanced-force ratio; the load factor λ.
        block : int
            The block (``"displacement"``), numbered as in the first model of
            the sequence.
        bolt : int
            The bolt (``"bolt_force"``), as returned by ``model.add_bolt``.
        """
        if not isinstance(name, str) or not name:
            raise InputError(f"a monitored quantity needs a name, got {name!r}")
        if any(q.name == name for q in self.quantities):
            raise InputError(f"the monitor already follows {name!r}")
        if kind not in KINDS:
            raise InputError(f"unknown monitored quantity {kind!r}; use one of {KINDS}")
        col = -1
        if kind == "displacement":
            if int(block) < 0:
                raise InputError(f"{name!r}: a displacement needs block= (a block number)")
            cols = dof_columns(dof) if isinstance(dof, str) else []
            if len(cols) != 1:
                raise InputError(f"{name!r}: dof must be one DOF name (ux … rz), got {dof!r}")
            col = cols[0]
        if kind == "bolt_force" and int(bolt) < 0:
            raise InputError(f"{name!r}: a bolt force needs bolt= (the bolt's index)")
        self.quantities.append(Quantity(name, kind, int(block), int(col), int(bolt)))
        return self

    def record(self, model: Model, results: Any, stage: str = "") -> Monitor:
        """Append the steps of ``results`` (a Result or a sequence, e.g. ``result.steps``).

        Parameters
        ----------
        model : Model
            The model those results solved (its blocks' original numbers).
        results : Result or sequence of Result
        stage : str
            The stage's name, kept with every record.
        """
        seq = [results] if isinstance(results, Result) else list(results)
        if not all(isinstance(r, Result) for r in seq):
            raise InputError("record() takes a Result or a sequence of Results")
        ids = _original_ids(model)
        for r in seq:
            rec: dict[str, Any] = {"stage": stage, "step": len(self.records) + 1,
                                   "load_factor": float(r.load_factor)}  # fmt: skip
            for q in self.quantities:
                rec[q.name] = _value(q, r, ids)
            self.records.append(rec)
        return self

    def series(self, name: str) -> np.ndarray:
        """The values of one quantity over the recorded steps, (S,)."""
        if name != "load_factor" and not any(q.name == name for q in self.quantities):
            raise InputError(f"the monitor does not follow {name!r}")
        return np.array([r[name] for r in self.records], dtype=float)

    def stages(self) -> list[tuple[str, int, int]]:
        """(name, first step, last step) of every stage, in order."""
        out: list[tuple[str, int, int]] = []
        for r in self.records:
            if out and out[-1][0] == r["stage"]:
                out[-1] = (out[-1][0], out[-1][1], r["step"])
            else:
                out.append((r["stage"], r["step"], r["step"]))
        return out

    def __repr__(self) -> str:
        names = ", ".join(q.name for q in self.quantities) or "nothing"
        return f"<Monitor: {names}; {len(self.records)} steps in {len(self.stages())} stage(s)>"


def _original_ids(model: Model) -> np.ndarray:
    n = model.system.n_blocks
    return np.asarray(model.system.cell_data.get("original_block_id", np.arange(n)))


def _value(q: Quantity, r: Result, ids: np.ndarray) -> float:
    if q.kind == "load_factor":
        return float(r.load_factor)
    if q.kind == "unbalanced":
        res = r.history[-1].get("residuals") if r.history else None
        return float(res[-1]) if res else float(r.info.get("residual", np.nan))
    if q.kind == "displacement":
        at = np.flatnonzero(ids == q.block)
        return float(np.asarray(r.dofs)[at[0], q.column]) if len(at) else np.nan
    bolts = r.info.get("bolts")
    if not bolts:
        return np.nan
    mine = np.asarray(bolts["bolt"]) == q.bolt
    return float(np.max(np.asarray(bolts["axial_force"])[mine])) if mine.any() else np.nan


__all__ = ["KINDS", "Monitor", "Quantity"]

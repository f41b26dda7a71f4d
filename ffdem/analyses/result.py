"""The result of a solve.

A :class:`Result` is built once, by :func:`ffdem.analyses.common.finish`, and
is frozen: no driver changes it after it is returned (its arrays belong to
the caller). Everything a later solve needs from it (staged loading with
``initial=``) is a typed field; ``info`` holds diagnostics only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import History
from ..model import html_table


@dataclass(frozen=True)
class Result:
    """Fields and run information of a solve.

    Attributes
    ----------
    displacement : (N, 3) float, m
        Block translations (of the centroids).
    rotation : (N, 3) float, rad
        Block small rotations.
    stress : (N, 3, 3) float, Pa
        Block-average (Love–Weber) Cauchy stress, tension positive.
    contact_normal_stress : (M,) float, Pa
        Mean normal traction of each contact, tension positive.
    contact_shear_stress : (M,) float, Pa
        Magnitude of the mean shear traction.
    contact_state : (M,) int
        0 stick, 1 slip at any point, 2 open at any point.
    load_factor : float
        λ reached (1 for a completed solve).
    converged : bool
    iterations : int
        Newton iterations (1 for a linear solve) or CG / explicit steps.
    history : list of dict
        One dict per load step.
    timings : dict of str to float, s
        ``build`` (pattern and constraint set-up), ``assemble``, ``factor``,
        ``solve`` and ``post`` (stress recovery), plus ``total``.
    info : dict
        Solver details (method, backend, BLAS, DOF counts, ...). For
        compatibility it also holds ``reactions`` and, after a nonlinear
        solve, ``point_state``, ``point_history`` and ``applied_loads``: the
        same arrays as the fields below.
    reactions : (N, 6) float, N and N·m, or None
        Force and moment the supports apply to each block (``K q − F`` on the
        constrained DOFs, zero elsewhere).
    applied_loads : (N, 6) float, N and N·m, or None
        External loads acting in this state (λ × the model's loads, or for a
        staged solve F₀ + λ (F − F₀)).
    point_state : (Q,) int or None
        State of every contact quadrature point: 0 stick, 1 slip, 2 open
        (solves with nonlinear joints; None for a linear solve).
    point_history : History or None
        Per-point history (failed flags, plastic slip) of the last converged
        state (:class:`ffdem.laws.constitutive.History`); what a staged solve
        (``initial=``) starts from. None for a linear solve.
    strain : (N, 3, 3) float or None
        Constant strain of each block (tensor components, not engineering
        shears) for a model with deformable blocks, zero for its rigid blocks;
        None for a rigid-block model. The stress of a deformable block is
        ``C : strain`` (plus its initial stress, if any).
    steps : tuple of Result
        The state of every converged load step of a Newton solve run with
        ``keep_steps=True``, in order (each built like the final result; the
        last one is the final state); empty otherwise. Pass it to
        ``ffdem.write_pvd(path, model, result.steps)`` for a time series.
    recovered_stress : (N, 3, 3) float, Pa, or None
        Face-traction stress read-out (``ffdem.assembly.stress.face_traction_stress``):
        the Love–Weber average with every face's traction replaced by its
        resultant at the face centroid. Exact for uniform stress, and for linear
        stress on box-shaped blocks; for constant-strain blocks it leaves out the
        couples of the bonding springs' penalty on the strain jumps, and is the
        better estimate of the stress at the block centroid (docs/theory.md §13,
        "Stress recovery"). ``stress`` stays the raw block average (``C : ε`` for
        deformable blocks). NaN on the halo blocks of a distributed model's piece.
    system_digest : str or None
        :attr:`BlockSystem.digest <ffdem.geometry.BlockSystem.digest>` of the block
        system the result was solved on (output refuses a result of another system).
    kind_dofs : (N, nd − 6) float or None
        The DOFs beyond the rigid six of a model with other block kinds
        (:mod:`ffdem.kinds`; for constant-strain blocks the Voigt strains with
        engineering shears), in the columns of the model's layout
        (``model.layout().names[6:]``); None for a rigid-block model. A staged
        solve (``initial=``) starts from them.
    applied_dyads, applied_couples : (N, 3, 3) float, N·m, or None
        The load dyads (Σ r ⊗ F of the loads about each centroid) and traction
        couples acting in this state, from which ``stress`` and
        ``recovered_stress`` were read out: λ × the model's for a plain solve,
        ``D₀ + λ (D − D₀)`` for a staged one (``initial=``), so that a
        later solve staged on this state continues from the right loads.
    """

    displacement: FloatArray
    rotation: FloatArray
    stress: FloatArray
    contact_normal_stress: FloatArray
    contact_shear_stress: FloatArray
    contact_state: IntArray
    load_factor: float = 1.0
    converged: bool = True
    iterations: int = 1
    history: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    reactions: FloatArray | None = None
    applied_loads: FloatArray | None = None
    point_state: IntArray | None = None
    point_history: History | None = None
    strain: FloatArray | None = None
    steps: tuple[Result, ...] = ()
    recovered_stress: FloatArray | None = None
    applied_dyads: FloatArray | None = None
    applied_couples: FloatArray | None = None
    kind_dofs: FloatArray | None = None
    system_digest: str | None = None

    @property
    def dofs(self) -> FloatArray:
        """(N, 6) block DOFs ``(ux, uy, uz, rx, ry, rz)``."""
        return np.hstack([self.displacement, self.rotation])

    def summary(self) -> list[tuple[str, str]]:
        """The run at a glance, as (label, text) rows: the body of the repr and HTML table."""
        how = ", ".join(
            f"{k} {self.info[k]}" for k in ("method", "solver", "backend") if k in self.info
        )
        codes = np.asarray(self.contact_state, dtype=np.int64).ravel()
        states = np.bincount(codes[codes >= 0], minlength=3)  # negative: no state (halo)
        names = ("stick", "slip", "open")
        contacts = ", ".join(f"{int(n)} {names[i] if i < 3 else i}" for i, n in enumerate(states))
        rows = [
            ("converged", "yes" if self.converged else "no"),
            ("load factor", f"{self.load_factor:g}"),
            ("iterations", f"{self.iterations}"),
            ("method", how or "not recorded"),
            ("max |displacement|", f"{_max_norm(self.displacement):.4g} m"),
            ("max |rotation|", f"{_max_abs(self.rotation):.4g} rad"),
            ("max |stress|", f"{_max_abs(self.stress):.4g} Pa (largest |σ_ij| of a block)"),
            ("contacts", contacts),
        ]
        if self.kind_dofs is not None:
            rows.append(("kind DOFs", f"{self.kind_dofs.shape[1]} per block beyond the rigid six"))
        if self.steps:
            rows.append(("steps kept", f"{len(self.steps)}"))
        if isinstance(self.info.get("bolts"), dict):
            rows.append(("bolts", _bolt_text(self.info["bolts"])))
        return rows

    def __repr__(self) -> str:
        # Defined here, so the dataclass keeps it: its generated repr printed every
        # array (kilobytes for a small model). Equality and replace() are the dataclass's.
        r = dict(self.summary())
        state = "converged" if self.converged else "NOT converged"
        lines = [
            f"<Result: {state}, load factor {r['load factor']}, {r['iterations']} "
            f"iteration{'' if self.iterations == 1 else 's'} ({r['method']})",
            f"  max |u| {r['max |displacement|']}, max |rotation| {r['max |rotation|']}, "
            f"max |σ_ij| {_max_abs(self.stress):.4g} Pa",
            f"  contacts: {r['contacts']}",
        ]
        extra = [f"{k}: {r[k]}" for k in ("kind DOFs", "steps kept", "bolts") if k in r]
        if extra:
            lines.append("  " + "; ".join(extra))
        return "\n".join(lines) + ">"

    def _repr_html_(self) -> str:
        """The :meth:`summary` as a small HTML table, for notebooks."""
        return html_table("ffdem.Result", self.summary())


def _bolt_text(b: dict[str, Any]) -> str:
    """``"3 springs of 2 bolts, max N 1.2e5 N; 1 at capacity (bolt 0)"``: the bolts at a glance."""
    state = np.asarray(b.get("state", b.get("at_capacity", ())))
    bolt = np.asarray(b.get("bolt", ()), dtype=np.int64)
    axial = np.asarray(b.get("axial_force", ()), dtype=float)
    at = state != 0
    text = f"{len(bolt)} springs of {len(np.unique(bolt))} bolts, max N {_max_abs(axial):.4g} N"
    if at.any():
        names = ", ".join(str(int(i)) for i in np.unique(bolt[at]))
        text += f"; {int(at.sum())} AT CAPACITY (bolt {names})"
    return text


def _max_abs(a: Any) -> float:
    """Largest |entry| of ``a`` over its finite entries (NaN marks halo blocks); 0 if none."""
    v = np.abs(np.asarray(a, dtype=float))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


def _max_norm(a: Any) -> float:
    """Largest row norm of an (N, 3) array over its finite rows; 0 if none."""
    return _max_abs(np.linalg.norm(np.asarray(a, dtype=float).reshape(-1, 3), axis=1))

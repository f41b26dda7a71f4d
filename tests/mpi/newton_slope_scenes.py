"""Run under ``mpiexec -n P``: Newton on a distributed jointed slope, and its checkpoints.

The scene: a 45° slope prism (8 m × 1 m × 6 m) cut by :func:`ffdem.cut_blocks`
into 44 blocks by a set dipping 30° out of the face, one dipping 70° into it
and a vertical set across the width; associative Mohr–Coulomb joints
(φ = ψ = 35°, c = 10 kPa, tensile strength 1 kPa); the base row and the back
column fixed. Stage 1 is gravity (joints already slip and open); stage 2 a
lateral ramp on every free block (``initial=`` stage 1) to collapse, near
λ = 0.62. The model is cut by :func:`ffdem.parallel.distribute_system`.

Comparisons (one JSON report per rank, ``<out>/<mode>_rank<r>.json``):

- ``direct``: the uninterrupted distributed solve against the serial one
  (rank 0, ``method="direct"``), largest relative differences of the owned
  blocks' motion, the local points' tractions and plastic history, λ, the
  collapse flag and bracket, and the point states where the serial state is
  beyond a margin from its threshold (:func:`robust_states`).
- checkpoints: stage 2 with ``checkpoint=`` stopped by its callback after
  ``STOP`` steps (the file then holds step ``STOP - 1``), written on this
  partition (mode ``write``, and serially by rank 0) and resumed on others
  (mode ``resume``: the file written on 2 ranks, and the serial one, resumed
  on P ranks; on rank 0 the file written on 2 ranks also resumed serially);
  each resumed run is compared with the serial uninterrupted one.
- output: the ``write`` run writes its uninterrupted result with
  :func:`ffdem.write_pvtu` (``<out>/slope2.pvtu`` and its contacts and points).

The serial solves certify a failed step along the step's own directions only
(``MAX_CANDIDATE_DOFS = 0``: as a serial solve of a model above that size
does), which is what the distributed solve does; with it the collapse
brackets are comparable. The distributed tangents are factored by MUMPS
(``petsc_solver="mumps"``), so the iterates of a failed step, and so the
bisection, follow the serial ones to rounding. Used by
tests/parallel/test_newton_slope.py.
"""

from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

import ffdem
import ffdem.analyses.step as step
from ffdem.assembly.kinematics import relative_displacement
from ffdem.laws.constitutive import OPEN, SLIP, STICK, History, face_rotations, point_laws, to_local
from ffdem.parallel import distribute_system
from ffdem.validation.scenes import section_prism

LAW = ffdem.MohrCoulomb(
    kn=1e9, ks=4e8, friction_angle=35.0, dilation_angle=35.0, cohesion=1e4, tensile_strength=1e3
)
OPTS: dict[str, Any] = dict(tol=1e-11, collapse_bound="none", min_step=1e-3)
PETSC: dict[str, Any] = dict(petsc_solver="mumps", krylov_tol=1e-13)
PUSH = 2.5e3  # N per free block at λ = 1: collapse near λ = 0.62
STOP = 5  # the callback stops stage 2 after this step: its checkpoint is step STOP - 1
#: A point's state is compared where its deciding quantity is beyond this share
#: of the largest traction from its threshold (the solves agree to ~1e-11).
MARGIN = 1e-6


class Stop(Exception):
    """Raised by the callback: the interruption of a checkpointed run."""


def slope() -> ffdem.BlockSystem:
    verts, faces = section_prism([(0, 0), (8, 0), (8, 2), (4, 6), (0, 6)], 1.0)
    sets = [ffdem.JointSet(30, 90, 1.5), ffdem.JointSet(70, 270, 2.0), ffdem.JointSet(90, 0, 0.5)]
    return ffdem.cut_blocks((verts, faces), sets)


def gravity_stage(system: ffdem.BlockSystem, method: str) -> tuple[ffdem.Model, ffdem.Result]:
    m = ffdem.Model(system, LAW)
    x = system.centroids
    m.fix((x[:, 2] < 1.0) | (x[:, 0] < 1.0))
    m.add_gravity(2500.0)
    extra = PETSC if method == "petsc" else {}
    r1 = ffdem.solve(m, method=method, steps=2, **OPTS, **extra)
    m.add_force(~m.constrained.any(axis=1), (PUSH, 0.0, 0.0))
    return m, r1


def ramp(
    m: ffdem.Model,
    r1: ffdem.Result,
    method: str,
    checkpoint: Any = None,
    resume: Any = None,
    stop: bool = False,
    pvtu: Any = None,
) -> dict[str, Any]:
    """Stage 2 and what is compared of it (empty when the callback stopped it); its
    final state written by :func:`ffdem.write_pvtu` to ``pvtu`` when given."""
    extra = PETSC if method == "petsc" else {}

    def callback(record: dict[str, Any], dofs: Any, tau: Any) -> None:
        if stop and record["step"] == STOP:
            raise Stop

    out: dict[str, Any] = {}
    try:
        r = ffdem.solve(
            m,
            method=method,
            steps=8,
            initial=r1,
            checkpoint=checkpoint,
            resume=resume,
            keep_steps=True,
            callback=callback,
            **OPTS,
            **extra,
        )
        out.update(collapse=False, bracket=None, failed=False)
    except Stop:
        return {}
    except ffdem.ConvergenceError as exc:
        r = exc.result
        out.update(collapse=bool(exc.collapse), bracket=list(exc.bracket), failed=True)
    tau = ffdem.io.fields.point_results(m, r).traction
    if pvtu is not None:
        ffdem.write_pvtu(pvtu, m, r)
    out.update(
        lam=float(r.load_factor),
        u=r.displacement,
        rot=r.rotation,
        tau=tau,
        state=r.point_state,
        plastic=r.point_history.plastic,
        first_step=r.history[0]["step"] if r.history else None,
        last_step=r.history[-1]["step"] if r.history else None,
        prev=r.steps[-2].point_history if len(r.steps) > 1 else None,
    )
    return out


def robust_states(m: ffdem.Model, dofs: np.ndarray, prev: History) -> np.ndarray:
    """(Q,) bool: the serial points whose state is decided beyond :data:`MARGIN` from
    every threshold on the way (a state at its threshold is never compared).

    The law's decisions (:func:`ffdem.laws.constitutive.evaluate`) from the trial
    tractions of the final DOFs over the history before the last step: the yield
    value ``f = |τ_s| + σ_n tan φ − c`` decides slip; then σ_n − T decides opening
    (for a sliding point the returned σ_n against the residual T, and the returned
    shear limit, which opens the point below zero). Each must be farther than
    MARGIN × (the largest trial traction and strength) from zero.
    """
    s = m.system
    law = point_laws(m.laws, m.law_index, s)
    delta = to_local(s, relative_displacement(s, dofs), face_rotations(s))
    g = prev.plastic
    c = np.where(prev.failed, law.res_cohesion, law.cohesion)
    T = np.where(prev.failed, law.res_tensile, law.tensile)
    sn = law.kn * (delta[:, 0] - g[:, 0])
    qn = np.linalg.norm(law.ks[:, None] * (delta[:, 1:] - g[:, 1:]), axis=1)
    f = qn + sn * law.tan_phi - c
    H = law.ks + law.kn * law.tan_phi * law.tan_psi
    sn_ret = sn - law.kn * law.tan_psi * (qn + sn * law.tan_phi - law.res_cohesion) / H
    tlim_ret = law.res_cohesion - sn_ret * law.tan_phi
    scale = MARGIN * float(np.max(np.abs(sn) + qn + c + T))
    slide = f > scale
    ok = np.abs(f) > scale
    ok &= np.where(
        slide,
        (np.abs(sn_ret - law.res_tensile) > scale) & (np.abs(tlim_ret) > scale) & (qn > scale),
        np.abs(sn - T) > scale,
    )
    return ok


def rel(a: np.ndarray, b: np.ndarray) -> float:
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))


def compare(
    got: dict[str, Any],
    ref: dict[str, Any],
    ids: np.ndarray,
    own: np.ndarray,
    pts: np.ndarray,
    robust: np.ndarray,
) -> dict[str, Any]:
    """Largest relative differences of a (piece's) solve from the serial reference."""
    keep = robust[pts]
    return {
        "u": rel(got["u"][own], ref["u"][ids[own]]),
        "rot": rel(got["rot"][own], ref["rot"][ids[own]]),
        "tau": rel(got["tau"], ref["tau"][pts]),
        "plastic": rel(got["plastic"], ref["plastic"][pts]),
        "lam": abs(got["lam"] - ref["lam"]) / abs(ref["lam"]),
        "states_compared": int(np.sum(keep)),
        "states_differ": int(np.sum(got["state"][keep] != ref["state"][pts][keep])),
        "collapse": [got["collapse"], ref["collapse"]],
        "failed": [got["failed"], ref["failed"]],
        "bracket": [got["bracket"], ref["bracket"]],
        "first_step": [got["first_step"], ref["first_step"]],
        "last_step": [got["last_step"], ref["last_step"]],
    }


def reference(out: Path, comm: Any) -> dict[str, Any]:
    """The serial uninterrupted solve (computed once, by the ``write`` run) and its
    robust points; the serial checkpoint (``serial.npz``) is written alongside."""
    path = out / "reference.pkl"
    if comm.Get_rank() == 0 and not path.exists():
        system = slope()
        m, r1 = gravity_stage(system, "direct")
        ref = ramp(m, r1, "direct")
        ramp(m, r1, "direct", checkpoint=out / "serial.npz", stop=True)
        ref["n_blocks"] = system.n_blocks
        ref["contacts"] = np.arange(system.contacts.n_contacts)
        ref["robust"] = robust_states(m, np.hstack([ref["u"], ref["rot"]]), ref["prev"])
        ref["counts"] = {
            name: int(np.sum(ref["robust"] & (ref["state"] == v)))
            for name, v in (("stick", STICK), ("slip", SLIP), ("open", OPEN))
        }
        path.write_bytes(pickle.dumps(ref))
    comm.Barrier()
    return pickle.loads(path.read_bytes())


def main(out_dir: str, mode: str) -> None:
    step.MAX_CANDIDATE_DOFS = 0  # serial certificates along the step's own directions only
    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    out = Path(out_dir)
    ref = reference(out, comm)
    piece = distribute_system(slope())
    ids, own, pts = piece.serial_ids, piece.owned, piece.serial_points
    m, r1 = gravity_stage(piece, "petsc")
    report: dict[str, Any] = {"rank": rank, "size": size, "counts": ref["counts"]}
    pvtu = out / f"slope{size}.pvtu" if mode == "write" else None
    got = ramp(m, r1, "petsc", pvtu=pvtu)
    report["direct"] = compare(got, ref, ids, own, pts, ref["robust"])
    if mode == "write":
        stopped = ramp(m, r1, "petsc", checkpoint=out / "dist2.npz", stop=True)
        report["stopped"] = not stopped
    else:
        for name in ("dist2", "serial"):
            got = ramp(m, r1, "petsc", resume=out / f"{name}.npz")
            report[f"resume_{name}"] = compare(got, ref, ids, own, pts, ref["robust"])
        report["refused"] = refusals(m, r1, out)
        if rank == 0:  # the file written on 2 ranks, resumed serially
            ms, r1s = gravity_stage(slope(), "direct")
            got = ramp(ms, r1s, "direct", resume=out / "dist2.npz")
            n = np.arange(ms.system.n_blocks)
            q = np.arange(len(ms.system.contacts.qp_weights))
            report["serial_resume_dist2"] = compare(got, ref, n, n >= 0, q, ref["robust"])
    Path(out, f"{mode}{size}_rank{rank}.json").write_text(json.dumps(report, indent=1))


def refusals(m: ffdem.Model, r1: ffdem.Result, out: Path) -> list[str]:
    """The InputError of every rank for a bad resume or checkpoint path and for the
    checkpoint of another model (the stage-2 loads doubled), or "no error"."""
    got = []
    other = ffdem.Model(m.system, LAW)
    other.fix(m.constrained.any(axis=1))
    other.add_gravity(2500.0)
    other.add_force(~m.constrained.any(axis=1), (2 * PUSH, 0.0, 0.0))
    cases = [
        (m, dict(resume=out / "missing.npz")),
        (m, dict(checkpoint=out / "no" / "c.npz")),
        (other, dict(resume=out / "dist2.npz")),
    ]
    for model, kw in cases:
        try:
            ffdem.solve(model, method="petsc", steps=8, initial=r1, **kw, **OPTS, **PETSC)
            got.append("no error")
        except ffdem.InputError as exc:
            got.append(str(exc))
    return got


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

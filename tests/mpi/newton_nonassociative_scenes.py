"""Run under ``mpiexec -n P``: Newton with non-associative joints (ψ = 0) on a distributed slope.

The jointed slope of ``newton_slope_scenes.py`` (44 blocks from ``cut_blocks``,
φ = 35°, c = 10 kPa, T = 1 kPa) with ψ = 0: gravity, then a lateral ramp on
every free block, (a) to half the push, which the slope carries, and (b) to
the full push, past its collapse. The distributed solve (``petsc_solver=
"mumps"``) is compared with the serial one (rank 0, ``method="direct"``), both
with full Newton tangents (``tangent="full"``: the serial default for ψ < φ is
the modified tangent, another iteration) and the serial mechanism candidate
off (as on a distributed model). Each rank writes ``<out>/rank<r>.json``:

- (a) the largest relative differences of the owned blocks' motion, the
  local points' tractions and plastic history, and λ;
- (b) λ, the collapse flag and the bracket of both solves, and the motion's
  largest difference with the blocks that differ by more than 1e-6 of the
  largest motion and their contacts' serial states (``differing_blocks``;
  reported, not asserted: near the collapse the last converged state of a
  ψ = 0 model is not unique where blocks hang by a single closed contact, and
  the semismooth iterates of MUMPS and SuperLU reach different ones).

Used by tests/parallel/test_newton_nonassociative.py.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from mpi4py import MPI

import ffdem
import ffdem.analyses.step as step
from ffdem.parallel import distribute_system

sys.path.insert(0, str(Path(__file__).resolve().parent))
import newton_slope_scenes as S  # noqa: E402  (the scene, shared)

S.LAW = ffdem.MohrCoulomb(
    kn=1e9, ks=4e8, friction_angle=35.0, dilation_angle=0.0, cohesion=1e4, tensile_strength=1e3
)


def run(system: ffdem.BlockSystem, method: str, scale: float) -> dict[str, Any]:
    m, r1 = S.gravity_stage(system, method)
    m.loads[:, 0] *= scale
    extra = S.PETSC if method == "petsc" else {}
    out: dict[str, Any] = {"failed": False, "collapse": False, "bracket": None}
    try:
        r = ffdem.solve(m, method=method, steps=8, initial=r1, tangent="full", **S.OPTS, **extra)
    except ffdem.ConvergenceError as exc:
        r = exc.result
        out.update(failed=True, collapse=bool(exc.collapse), bracket=list(exc.bracket))
    tau = ffdem.io.fields.point_results(m, r).traction
    out.update(lam=float(r.load_factor), u=r.displacement, rot=r.rotation, tau=tau,
               plastic=r.point_history.plastic, state=r.contact_state,
               pairs=system.contacts.pairs)  # fmt: skip
    return out


def differing(got: dict[str, Any], ref: dict[str, Any], ids: Any, own: Any) -> list[dict]:
    """The owned blocks whose motion differs from serial by more than 1e-6 of the largest
    motion, each with the serial states of its contacts (what the note on the collapse
    case says: those blocks hang by one closed contact)."""
    scale = float(abs(ref["u"]).max())
    diff = abs(got["u"][own] - ref["u"][ids[own]]).max(axis=1) / scale
    out = []
    for b, d in zip(ids[own][diff > 1e-6], diff[diff > 1e-6], strict=True):
        touching = (ref["pairs"][:, 0] == b) | (ref["pairs"][:, 1] == b)
        states = [int(x) for x in ref["state"][touching]]
        out.append({"block": int(b), "difference": float(d), "contact_states": states})
    return out


def main(out_dir: str) -> None:
    comm = MPI.COMM_WORLD
    step.MAX_CANDIDATE_DOFS = 0  # the serial solve certifies as the distributed one does
    piece = distribute_system(S.slope())
    ids, own, pts = piece.serial_ids, piece.owned, piece.serial_points
    report: dict[str, Any] = {"rank": comm.rank, "size": comm.size}
    for name, scale in (("carried", 0.5), ("collapse", 1.0)):
        ref = run(S.slope(), "direct", scale) if comm.rank == 0 else None
        ref = comm.bcast(ref, root=0)
        got = run(piece, "petsc", scale)
        report[name] = {
            "u": S.rel(got["u"][own], ref["u"][ids[own]]),
            "rot": S.rel(got["rot"][own], ref["rot"][ids[own]]),
            "tau": S.rel(got["tau"], ref["tau"][pts]),
            "plastic": S.rel(got["plastic"], ref["plastic"][pts]),
            "lam": [got["lam"], ref["lam"]],
            "failed": [got["failed"], ref["failed"]],
            "collapse": [got["collapse"], ref["collapse"]],
            "bracket": [got["bracket"], ref["bracket"]],
            "differing_blocks": differing(got, ref, ids, own),
        }
    Path(out_dir, f"rank{comm.rank}.json").write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main(sys.argv[1])

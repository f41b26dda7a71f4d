"""Run under ``mpiexec -n P``: Newton on a distributed model against the serial solve.

A box grid of blocks on Mohr–Coulomb joints (no cohesion, a small tensile
strength), its bottom layer fixed, loaded by gravity (stage 1) and then by a
lateral ramp on the upper blocks (stage 2, ``initial=`` the gravity state) past
the load at which they slide and tip: joints slip and open, and the ramp ends in
a collapse. Rank 0 solves the serial model (``box_grid``, ``method="direct"``,
the same options); every rank compares its own piece with it (displacements,
rotations, contact states and tractions, the plastic history of every local
point, the load factor, the collapse flag and bracket) and writes the largest
relative differences to ``<out>/rank<r>.json``. Used by
tests/parallel/test_newton_distributed.py.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import ffdem
from ffdem.parallel import distributed_box_grid

SHAPE = (4, 2, 3)
SPACING = 1.0
LAW = ffdem.MohrCoulomb(
    kn=1e9, ks=5e8, friction_angle=30.0, dilation_angle=30.0, cohesion=0.0, tensile_strength=1e3
)
OPTS = dict(tol=1e-11, krylov_tol=1e-13, collapse_bound="none", min_step=1e-3)
PUSH = 2.0e4  # N per upper block at λ = 1: beyond what friction holds


def model_of(system: ffdem.BlockSystem) -> ffdem.Model:
    m = ffdem.Model(system, LAW)
    z = system.centroids[:, 2]
    m.fix(z < 1.0)
    m.add_gravity(2500.0)
    return m


def solve_staged(system: ffdem.BlockSystem, method: str) -> dict:
    m = model_of(system)
    opts = dict(OPTS)
    if method == "petsc":  # the preconditioner under test (default "auto": smoothed aggregation)
        opts["petsc_solver"] = os.environ.get("FFDEM_TEST_PETSC_SOLVER", "auto")
    r1 = ffdem.solve(m, method=method, steps=2, **opts)
    z = system.centroids[:, 2]
    m.add_force(z > 1.0, (PUSH, 0.0, 0.0))
    out: dict = {}
    try:
        r = ffdem.solve(m, method=method, steps=8, initial=r1, **opts)
        out.update(collapse=False, bracket=None, failed=False)
    except ffdem.ConvergenceError as exc:
        r = exc.result
        out.update(collapse=bool(exc.collapse), bracket=list(exc.bracket), failed=True)
    c = system.contacts
    out.update(
        lam=float(r.load_factor),
        u=r.displacement,
        rot=r.rotation,
        state=r.contact_state,
        sn=r.contact_normal_stress,
        ss=r.contact_shear_stress,
        plastic=r.point_history.plastic,
        pairs=c.pairs,
        qp_offsets=c.qp_offsets,
        n_slip=sum(h["n_slip"] for h in r.history),
        n_open=sum(h["n_open"] for h in r.history),
        steps=len(r.history),
    )
    return out


def rel(a: np.ndarray, b: np.ndarray) -> float:
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))


def main(out_dir: str) -> None:
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    ref = solve_staged(ffdem.box_grid(SHAPE, SPACING), "direct") if rank == 0 else None
    ref = comm.bcast(ref, root=0)
    piece = distributed_box_grid(SHAPE, SPACING)
    got = solve_staged(piece, "petsc")
    ids = piece.serial_ids
    # Local contacts in the serial numbering (by their serial block pairs).
    sp = ref["pairs"]
    key = {(int(a), int(b)): i for i, (a, b) in enumerate(sp)}
    lp = ids[got["pairs"]]
    serial_c = np.array([key[(int(a), int(b))] for a, b in lp], dtype=np.int64)
    off, loff = ref["qp_offsets"], got["qp_offsets"]
    pts_ref = np.concatenate([np.arange(off[i], off[i + 1]) for i in serial_c])
    pts_loc = np.concatenate([np.arange(loff[j], loff[j + 1]) for j in range(len(serial_c))])
    own = piece.owned
    report = {
        "rank": rank,
        "size": comm.Get_size(),
        "u": rel(got["u"][own], ref["u"][ids[own]]),
        "rot": rel(got["rot"][own], ref["rot"][ids[own]]),
        "sn": rel(got["sn"], ref["sn"][serial_c]),
        "ss": rel(got["ss"], ref["ss"][serial_c]),
        "plastic": rel(got["plastic"][pts_loc], ref["plastic"][pts_ref]),
        "state_equal": bool(np.array_equal(got["state"], ref["state"][serial_c])),
        "lam": abs(got["lam"] - ref["lam"]) / max(abs(ref["lam"]), 1e-300),
        "collapse": [got["collapse"], ref["collapse"]],
        "failed": [got["failed"], ref["failed"]],
        "bracket": [got["bracket"], ref["bracket"]],
        "steps": [got["steps"], ref["steps"]],
        "n_slip": [got["n_slip"], ref["n_slip"]],
        "n_open": [got["n_open"], ref["n_open"]],
    }
    Path(out_dir, f"rank{rank}.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])

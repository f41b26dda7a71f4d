"""Run under ``mpiexec -n P``: dynamic relaxation on a distributed model against the serial one.

A box grid of blocks, its bottom layer fixed, solved by ``method="explicit"``
on the distributed model (:func:`ffdem.parallel.distributed_box_grid`) and
serially on :func:`ffdem.box_grid` (rank 0) with the same options, in four scenes:

- ``elastic``: elastic joints, gravity and a lateral force on the top layer,
  physical masses, the local ratio, ``K q`` for the internal force;
- ``scaled``: the same with density scaling, the mean ratio and the internal
  force gathered from the point tractions, and a prescribed sideways
  displacement of one top block;
- ``mohr``: Mohr–Coulomb joints (φ = 30°, ψ = 0, small cohesion and tensile
  strength), gravity then a lateral push in two load stages, so that joints
  slip and open on the load path;
- ``gravity``: Mohr–Coulomb joints, two stages of gravity alone (stick);
- ``mixed``: elastic joints, Mohr–Coulomb on the contacts between blocks of
  the grid's last two columns (x > 2): on three ranks one rank's piece has
  only elastic joints while the model is nonlinear;
- ``capped``: the ``mohr`` scene stopped by ``max_steps`` during its ramp
  (a ConvergenceError on every rank, its ``.result`` compared);
- ``mohr_rcb``: the ``mohr`` scene on :func:`ffdem.parallel.distribute_system`
  of the serial grid (recursive coordinate bisection: other cuts, local blocks
  in the serial order).

Every rank compares its piece with the serial result (displacements and
rotations of its owned blocks, the normal and shear tractions of its local
contacts, the steps, dt, the ratios, the load factor, the total mass) and
writes the largest relative differences to ``<out>/rank<r>.json``. Used by
tests/parallel/test_explicit_distributed.py.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

import ffdem
from ffdem.parallel import distribute_system, distributed_box_grid

SHAPE = (4, 2, 3)
SPACING = 1.0
ELASTIC = ffdem.Elastic(kn=1e9, ks=4e8)
MOHR = ffdem.MohrCoulomb(
    kn=1e9, ks=4e8, friction_angle=30.0, dilation_angle=0.0, cohesion=2e3, tensile_strength=1e3
)
PUSH = 1.2e4  # N per top block at λ = 1: points slip and joints open, the stack stands


def model_of(system: ffdem.BlockSystem, scene: str) -> ffdem.Model:
    scene = "mohr" if scene == "capped" else scene.removesuffix("_rcb")
    law = ELASTIC if scene in ("elastic", "scaled", "mixed") else MOHR
    m = ffdem.Model(system, law)
    if scene == "mixed":
        x_pairs = system.centroids[system.contacts.pairs, 0]
        m.set_law(x_pairs.min(axis=1) > 2.0, MOHR)
    z = system.centroids[:, 2]
    m.fix(z < 1.0)
    m.add_gravity(2500.0)
    if scene != "gravity":
        m.add_force(z > 2.0, (PUSH, 0.0, 0.0))
    if scene == "scaled":
        # The top block at the grid's x = y = 0 corner, wherever it lies in the piece.
        x = system.centroids
        corner = np.flatnonzero((x[:, 0] < 1.0) & (x[:, 1] < 1.0) & (x[:, 2] > 2.0))
        m.prescribe(corner, (1e-6, 0.0, 0.0), dofs=["ux"])
    return m


SOLVES: dict[str, dict[str, Any]] = {
    "elastic": dict(steps=1, tol=1e-9),
    "scaled": dict(steps=1, tol=1e-9, density_scaling=True, ratio="mean", internal="points"),
    "mohr": dict(steps=2, tol=1e-7, ramp_steps=400),
    "gravity": dict(steps=2, tol=1e-7, ramp_steps=200, damping=0.7),
}
SOLVES["mixed"] = dict(steps=1, tol=1e-7, ramp_steps=300)
SOLVES["capped"] = dict(SOLVES["mohr"], max_steps=250)
SOLVES["mohr_rcb"] = SOLVES["mohr"]


def solve(system: ffdem.BlockSystem, scene: str) -> dict[str, Any]:
    try:
        r = ffdem.solve(model_of(system, scene), method="explicit", **SOLVES[scene])
        stopped = False
    except ffdem.ConvergenceError as exc:  # max_steps: raised on every rank alike
        r, stopped = exc.result, True
    return {
        "stopped": stopped,
        "u": r.displacement,
        "rot": r.rotation,
        "sn": r.contact_normal_stress,
        "ss": r.contact_shear_stress,
        "state": r.contact_state,
        "pairs": system.contacts.pairs,
        "steps": int(r.iterations),
        "dt": float(r.info["dt"]),
        "ratio_local": float(r.info["ratio_local"]),
        "ratio_mean": float(r.info["ratio_mean"]),
        "lam": float(r.load_factor),
        "mass": float(r.info["total_mass"]),
        "n_free": int(r.info["n_free"]),
        "stages": [h["iterations"] for h in r.history],
        "distributed": bool(r.info.get("distributed", False)),
    }


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the largest reference entry."""
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))


def compare(piece: Any, got: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    ids, own = piece.serial_ids, piece.owned
    key = {(int(a), int(b)): i for i, (a, b) in enumerate(ref["pairs"])}
    serial_c = np.array([key[(int(a), int(b))] for a, b in ids[got["pairs"]]], dtype=np.int64)
    scalars = ("dt", "ratio_local", "ratio_mean", "lam", "mass")
    out = {k: abs(got[k] - ref[k]) / max(abs(ref[k]), 1e-300) for k in scalars}
    out.update(
        u=rel(got["u"][own], ref["u"][ids[own]]),
        rot=rel(got["rot"][own], ref["rot"][ids[own]]),
        sn=rel(got["sn"], ref["sn"][serial_c]),
        ss=rel(got["ss"], ref["ss"][serial_c]),
        steps=[got["steps"], ref["steps"]],
        stopped=[got["stopped"], ref["stopped"]],
        stages=[got["stages"], ref["stages"]],
        n_free=[got["n_free"], ref["n_free"]],
        slip_or_open=[int(np.sum(got["state"] > 0)), int(np.sum(ref["state"][serial_c] > 0))],
        distributed=[got["distributed"], ref["distributed"]],
        state_equal=bool(np.array_equal(got["state"], ref["state"][serial_c])),
    )
    return out


def main(out_dir: str) -> None:
    # A rank's piece may hold no top block: its empty add_force selection warns.
    warnings.filterwarnings("ignore", message=".*selection is empty.*")
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    serial = ffdem.box_grid(SHAPE, SPACING)
    pieces = {"grid": distributed_box_grid(SHAPE, SPACING), "rcb": distribute_system(serial)}
    report: dict[str, Any] = {"rank": rank, "size": comm.Get_size()}
    refs: dict[str, Any] = {}
    for scene in SOLVES:
        piece = pieces["rcb" if scene.endswith("_rcb") else "grid"]
        base = scene.removesuffix("_rcb")
        if base not in refs:
            refs[base] = comm.bcast(solve(serial, scene) if rank == 0 else None, root=0)
        report[scene] = compare(piece, solve(piece, scene), refs[base])
    Path(out_dir, f"rank{rank}.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])

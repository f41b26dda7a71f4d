"""Run under ``mpiexec -n P``: solve scenes on a distributed model (each rank its piece)
and write what rank r found to ``<out>/rank<r>.json``.

Used by tests/parallel/test_distributed.py. The script defines each model by position only
(masks of centroids and boundary faces), so the same lines build the serial model
on rank 0 for the reference; every rank compares its own blocks and contacts with
that reference after a broadcast, and rank 0 reads back the ``.pvtu`` with VTK.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import ffdem
from ffdem.parallel import distribute_system, distributed_box_grid, gather_owned

SHAPE = (6, 5, 8)
SPACING = (1.0, 1.2, 0.9)
TOL = 1e-10
LEAN = "-matptap_via allatonce_merged"  # parallel (MPIAIJ) matrices only: run with P > 1
#: ffdem's own levels down to 10 block rows, so that the small scenes have two or three
#: ("sa-lu": the default 500, where these scenes are solved by the coarse LU alone).
SA_LEVELS = "-ffdem_sa_max_coarse 10"


def supported(system: ffdem.BlockSystem) -> ffdem.Model:
    """Bottom fixed, top prescribed, gravity, position-dependent forces, a side traction."""
    m = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    z = system.centroids[:, 2]
    m.fix(z < 0.5)
    m.prescribe(z > 6.7, (1e-4, 0.0, -2e-4))
    m.add_gravity(2500.0)
    x = system.centroids
    m.add_force(
        np.ones(system.n_blocks, bool), 1e4 * np.c_[np.sin(x[:, 0]), np.cos(x[:, 1]), x[:, 2]]
    )
    b = system.boundary
    m.add_traction(
        b.normals[:, 0] > 0.5, lambda p: np.c_[-1e5 * (1 + p[:, 2]), 0 * p[:, 1], 0 * p[:, 2]]
    )
    return m


def floating(system: ffdem.BlockSystem) -> ffdem.Model:
    """No supports: squeezed along x and pulled along z by balanced tractions."""
    m = ffdem.Model(system, ffdem.Elastic(4e10, 1.5e10))
    n = system.boundary.normals
    for axis, p in ((0, -2e5), (2, 1e5)):
        for sign in (1, -1):
            m.add_traction(sign * n[:, axis] > 0.5, np.eye(3)[axis] * sign * p)
    return m


def arch(system: ffdem.BlockSystem) -> ffdem.Model:
    """A masonry arch (not a grid): springings fixed, own weight and a push on one side."""
    m = ffdem.Model(system, ffdem.Elastic(5e9, 2e9))
    m.fix(system.cell_sets["springings"])
    m.add_gravity(2000.0)
    m.add_force(system.centroids[:, 0] > 0.3, (-2e3, 0.0, 0.0))
    return m


def lower_half_fixed(system: ffdem.BlockSystem) -> ffdem.Model:
    """The lower half fixed: on two ranks (cut along z) rank 0 owns fixed blocks only, so
    ffdem's levels have a rank without aggregates (isolated nodes) and then without rows."""
    m = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.25, 1.0))
    z = system.centroids[:, 2]
    m.fix(z < 0.45 * 8 * SPACING[2] + 1e-9)
    m.add_gravity(2500.0)
    m.add_force(z > 6.0, (1e4, -2e3, 0.0))
    return m


#: name: (model builder, this rank's piece, the serial system)
SCENES = {
    "supported": (supported, lambda comm: distributed_box_grid(SHAPE, SPACING, comm=comm),
                  lambda: ffdem.box_grid(SHAPE, SPACING)),
    "floating": (floating, lambda comm: distributed_box_grid(SHAPE, SPACING, comm=comm),
                 lambda: ffdem.box_grid(SHAPE, SPACING)),
    "lower-half-fixed": (lower_half_fixed,
                         lambda comm: distributed_box_grid(SHAPE, SPACING, comm=comm),
                         lambda: ffdem.box_grid(SHAPE, SPACING)),
    "arch": (arch, lambda comm: distribute_system(ffdem.masonry.arch(24), comm=comm),
             lambda: ffdem.masonry.arch(24)),
}  # fmt: skip


def contact_keys(system: ffdem.BlockSystem, serial_ids: np.ndarray) -> np.ndarray:
    """A key per contact from the grid indices of its two blocks (same on any P)."""
    p = serial_ids[system.contacts.pairs]
    return p[:, 0] * 10**6 + p[:, 1]


def _halo_nan(res: ffdem.Result, piece) -> bool:
    """Both stresses of every halo block are NaN (not claimed)."""
    halo = ~piece.owned
    return bool(np.isnan(res.stress[halo]).all() and np.isnan(res.recovered_stress[halo]).all())


def compare(name, solver, comm, out, report) -> None:
    build, make_piece, make_serial = SCENES[name]
    piece = make_piece(comm)
    model = build(piece)
    # "gamg-lean": GAMG with the memory-lean parallel Galerkin product (docs/petsc.md,
    # Options), which must give the same answers within the solver tolerance.
    opts = {"gamg-lean": LEAN, "sa": SA_LEVELS}.get(solver)
    res = ffdem.solve(
        model, method="petsc", petsc_solver=solver.split("-")[0], tol=TOL, petsc_options=opts
    )
    ref = None
    if comm.rank == 0:
        serial = make_serial()
        r = ffdem.solve(build(serial), method="direct")
        ref = {
            "dofs": r.dofs, "stress": r.stress, "recovered": r.recovered_stress,
            "reactions": r.reactions,
            "sn": r.contact_normal_stress, "applied": r.applied_loads,
            "keys": contact_keys(serial, np.arange(serial.n_blocks)),
        }  # fmt: skip
    ref = comm.bcast(ref, root=0)
    own = piece.owned_blocks
    g = piece.serial_ids[own]
    scale = np.abs(ref["dofs"]).max()
    err = {
        "dofs": float(np.abs(res.dofs[own] - ref["dofs"][g]).max() / scale),
        "halo_dofs": float(np.abs(res.dofs - ref["dofs"][piece.serial_ids]).max() / scale),
        "stress": float(np.abs(res.stress[own] - ref["stress"][g]).max()
                        / np.abs(ref["stress"]).max()),
        "recovered": float(np.abs(res.recovered_stress[own] - ref["recovered"][g]).max()
                           / np.abs(ref["recovered"]).max()),
        # Relative to the larger of the reactions and the loads: a floating model's
        # only reaction (its pinned block) is zero up to rounding.
        "reactions": float(np.abs(res.reactions[own] - ref["reactions"][g]).max()
                           / max(np.abs(ref["reactions"]).max(), np.abs(ref["applied"]).max())),
    }  # fmt: skip
    keys = contact_keys(piece, piece.serial_ids)
    order = np.argsort(ref["keys"])
    pos = order[np.minimum(np.searchsorted(ref["keys"][order], keys), len(order) - 1)]
    assert np.array_equal(ref["keys"][pos], keys), "a local contact is not in the serial model"
    err["contacts"] = float(
        np.abs(res.contact_normal_stress - ref["sn"][pos]).max() / np.abs(ref["sn"]).max()
    )
    report[f"{name}-{solver}"] = {
        **err, "iterations": res.iterations, "residual": res.info["residual"],
        "floating": res.info["floating"], "local_blocks": piece.n_blocks,
        "owned": int(piece.owned.sum()), "model_rows": len(model.loads),
        "n_global": piece.n_global, "halo_nan": _halo_nan(res, piece),
        "levels": (res.info.get("hierarchy") or {}).get("block_rows"),
        "owned_free": int((~model.constrained[own]).any(axis=1).sum()),
    }  # fmt: skip
    if name == "supported" and solver == "mumps":
        path = ffdem.write_pvtu(out / "supported", model, res)
        u = gather_owned(piece, res.displacement, comm)
        if comm.rank == 0:
            report["pvtu"] = read_pvtu(path, u)


def _whole(rs, n_cols):
    """The BSR matrix of the ranks' rows (ffdem.solvers.petsc_mg.Rows), in rank order."""
    import scipy.sparse as sp

    counts = np.concatenate([np.diff(r.indptr) for r in rs])
    ptr = np.concatenate([[0], np.cumsum(counts)])
    values = np.concatenate([r.values for r in rs])
    cols = np.concatenate([r.cols for r in rs])
    return sp.bsr_matrix((values, cols, ptr), shape=(6 * (len(ptr) - 1), 6 * n_cols))


def sa_products(comm, report) -> None:
    """ffdem's distributed smoothed aggregation against the serial products of the gathered pieces.

    On each level: the prolongator ``P = T − (ω/ρ) D⁻¹ A T`` (T rebuilt on rank 0
    from the gathered aggregates and modes) and the coarse operator ``Pᵀ A P``,
    formed by scipy from the gathered rows, against what the ranks built with
    halo exchanges; and ρ against the largest eigenvalue of ``D⁻¹ A``.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import eigsh

    from ffdem.analyses.common import elastic_springs
    from ffdem.analyses.petsc.distributed import modes
    from ffdem.parallel.rows import block_rows
    from ffdem.solvers.amg_setup import tentative_prolongator
    from ffdem.solvers.petsc_mg import Rows, aggregations, coarsen

    piece = distributed_box_grid(SHAPE, SPACING, comm=comm)
    model = supported(piece)
    lo, hi = piece.owned_range
    ip, ij, iv = block_rows(piece, elastic_springs(model), piece.global_ids, lo, hi, piece.n_global)
    rows = Rows(ip, ij.astype(np.int64), iv, np.asarray(piece.offsets, np.int64), piece.n_global)
    B = modes(piece, piece.owned_blocks)
    errs = []
    for agg in aggregations(comm, rows, 0.05, 10, 10)[0]:
        level = coarsen(comm, rows, B, agg)
        c0 = comm.exscan(int(agg.shape[1]))  # the first global number of this rank's aggregates
        c0 = 0 if comm.rank == 0 else c0
        node_agg = np.full(rows.n_rows(), -1, dtype=np.int64)
        node_agg[np.repeat(np.arange(rows.n_rows()), np.diff(agg.indptr))] = agg.indices + c0
        parts = comm.gather((rows, level.P, level.coarse, node_agg, B, level.rho), root=0)
        if comm.rank == 0:
            A = _whole([p[0] for p in parts], parts[0][0].n_cols)
            P = _whole([p[1] for p in parts], parts[0][1].n_cols)
            C = _whole([p[2] for p in parts], parts[0][2].n_cols)
            na = np.concatenate([p[3] for p in parts])
            keep = na >= 0
            G = sp.csr_matrix(
                (np.ones(keep.sum()), (np.flatnonzero(keep), na[keep])),
                shape=(len(na), P.shape[1] // 6),
            )
            T, _ = tentative_prolongator(G, np.concatenate([p[4] for p in parts]), False)
            rho = parts[0][5]
            d = 1.0 / A.diagonal()
            P_ref = T - (4.0 / 3.0 / rho) * sp.diags(d) @ (A @ T)
            C_ref = P_ref.T @ A @ P_ref
            lam = eigsh(sp.diags(np.sqrt(d)) @ A @ sp.diags(np.sqrt(d)), k=1, which="LA")[0][0]
            errs.append({
                "P": float(abs(P - P_ref).max() / abs(P_ref).max()),
                "C": float(abs(C - C_ref).max() / abs(C_ref).max()),
                "rho_over_lambda": float(rho / lam),
                "same_rho": bool(all(p[5] == rho for p in parts)),
            })  # fmt: skip
        rows, B = level.coarse, level.B
    report["sa_products"] = comm.bcast(errs, root=0)


def read_pvtu(path: Path, u: np.ndarray) -> dict:
    """Read the .pvtu back with VTK: cell count, block ids and displacements."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    cd = grid.GetCellData()
    ids = vtk_to_numpy(cd.GetArray("block_id"))
    disp = vtk_to_numpy(cd.GetArray("displacement"))
    ranks = vtk_to_numpy(cd.GetArray("rank"))
    return {
        "cells": int(grid.GetNumberOfCells()),
        "ids_sorted": bool(np.array_equal(np.sort(ids), np.arange(len(u)))),
        "disp_err": float(np.abs(disp - u[ids]).max() / np.abs(u).max()),
        "ranks": sorted(set(int(r) for r in ranks)),
    }


def main() -> None:
    out = Path(sys.argv[1])
    comm = MPI.COMM_WORLD
    report: dict = {"rank": comm.rank, "size": comm.size}
    for name in SCENES:
        for solver in ("mumps", "gamg", "sa"):
            compare(name, solver, comm, out, report)
    compare("supported", "sa-lu", comm, out, report)
    sa_products(comm, report)
    if comm.size > 1:
        compare("supported", "gamg-lean", comm, out, report)
    # Bad input is refused with InputError, by name.
    piece = distributed_box_grid(SHAPE, SPACING, comm=comm)
    try:
        ffdem.solve(supported(piece), method="direct")
        report["direct_refused"] = comm.size == 1
    except ffdem.InputError as exc:
        report["direct_refused"] = "method='petsc'" in str(exc)
    # Refusals decided on one rank's blocks must reach every rank (or the others hang).
    bad = supported(piece)
    bad.loads[piece.serial_ids == 239, 0] = np.nan  # block 239 is rank 1's (add_force checks)
    try:
        ffdem.solve(bad, method="petsc")
        report["nan_refused"] = False
    except ffdem.InputError as exc:
        report["nan_refused"] = "block 239" in str(exc)
    roller = ffdem.Model(piece, ffdem.Elastic(1e9, 1e9))
    roller.fix(piece.serial_ids == 0, dofs=["uz"])  # block 0 is rank 0's
    roller.add_gravity(1000.0)
    try:
        ffdem.solve(roller, method="petsc")
        report["mechanism_refused"] = False
    except ffdem.MechanismError as exc:
        report["mechanism_refused"] = "too few supports" in str(exc)
    (out / f"rank{comm.rank}.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main()

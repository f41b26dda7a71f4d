"""Run under ``mpiexec -n P``: deformable-block scenes solved with method="petsc" and with
the serial direct solver on every rank; what rank r found goes to ``<out>/rank<r>.json``.

Used by tests/parallel/test_petsc_deformable.py. Every rank checks its own (gathered)
Result against its own serial direct solve, and the residual of the PETSc
solution in the serial 12-DOF matrix.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scene_gauge import in_solve_gauge  # tests/mpi/scene_gauge.py, beside this script

import ffdem
from ffdem.parallel import rank

TOL = 1e-10


def mixed_scene() -> ffdem.Model:
    """Rigid (x < 1.5) and deformable blocks: base fixed, top prescribed, random forces."""
    s = ffdem.box_grid((6, 4, 4), (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.set_deformable(s.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.prescribe(z > z.max() - 1e-9, (1e-4, 0.0, -2e-4))
    rng = np.random.default_rng(5)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 2e5)
    m.add_gravity(2500.0)
    return m


def floating_scene() -> ffdem.Model:
    """Calibrated deformable blocks, no supports, self-equilibrated x and z tractions."""
    s = ffdem.box_grid((5, 4, 4), 0.5)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.25, 0.5))
    m.set_deformable(s.centroids[:, 2] > 0.9)  # the top half deformable, the rest rigid
    b = s.boundary
    for axis, p in ((0, -2e6), (2, 1e6)):
        for sign in (-1.0, 1.0):
            faces = sign * b.normals[:, axis] > 0.5
            m.add_traction(faces, np.eye(3)[axis] * p * sign)
    return m


def confined_scene() -> ffdem.Model:
    """A laterally confined column under gravity: fixed strain components, partial supports."""
    s = ffdem.box_grid((2, 2, 6), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.0, 1.0))
    m.set_deformable(E=3e10, nu=0.25)
    m.fix(np.arange(s.n_blocks), ["ux", "uy", "rx", "ry", "rz", "exx", "eyy", "gxy"])
    m.fix(s.centroids[:, 2] < 1.0, ["uz"])
    m.add_gravity(2500.0)
    return m


def insitu_scene() -> ffdem.Model:
    """A deformable layer on a fixed rigid base with an in-situ stress, then a push."""
    s = ffdem.box_grid((3, 3, 5), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.25, 1.0))
    upper = s.centroids[:, 2] > 1.0
    m.set_deformable(upper, E=3e10, nu=0.25)
    m.fix(~upper)
    m.fix(upper, ["ux", "uy", "rx", "ry", "rz", "exx", "eyy", "gxy", "gyz", "gxz"])
    m.add_gravity(2500.0)
    k0 = 0.25 / 0.75

    def insitu(p: np.ndarray) -> np.ndarray:
        sv = 2500.0 * 9.81 * (p[:, 2] - 5.0)
        return np.einsum("q,ij->qij", sv, np.diag([k0, k0, 1.0]))

    m.set_initial_stress(insitu)
    m.add_force([s.n_blocks - 1], (0.0, 0.0, -1e5))
    return m


SCENES = {
    "mixed": mixed_scene,
    "floating": floating_scene,
    "confined": confined_scene,
    "insitu": insitu_scene,
}
RUNS = [
    ("mixed", "mumps", "auto"),
    ("mixed", "gamg", "auto"),
    ("mixed", "gamg", "rcb"),
    ("floating", "gamg", "auto"),
    ("floating", "mumps", "rcb"),
    ("confined", "mumps", "auto"),
    ("confined", "gamg", "auto"),
    ("insitu", "gamg", "auto"),
]


def serial_residual(model: ffdem.Model, r: ffdem.Result) -> float:
    """‖K_ff q_f − (F − K_fc q_c)_f‖ / ‖(F − K_fc q_c)_f‖ of a result, in the serial 12-DOF K."""
    from ffdem.analyses.common import elastic_springs, prepare
    from ffdem.analyses.dofs import engine_dofs
    from ffdem.io.fields import block_dofs

    setup = prepare(model)
    system = model.system
    dofs = engine_dofs(setup)
    K = dofs.layout.assemble(system, elastic_springs(model))
    cons = dofs.constrained
    F = dofs.loads.ravel()
    q = block_dofs(r).ravel().copy()
    if setup.plan.floating:  # compare in the gauge of the solve: subtract the pinned motion
        from ffdem.analyses.supports import rigid_modes

        B = np.zeros((system.n_blocks, 12, 6))
        B[:, :6] = rigid_modes(system).reshape(-1, 6, 6)
        q = in_solve_gauge(q, B.reshape(-1, 6), setup.plan.pinned_block, 12)
    free = ~cons.ravel()
    b = (F - K @ np.where(free, 0.0, q))[free]
    res = (K @ q - F)[free]
    return float(np.linalg.norm(res) / np.linalg.norm(b))


DIST_SHAPE = (8, 3, 4)
DIST_SPACING = (1.0, 1.2, 0.9)


def distributed_scene(system: ffdem.BlockSystem) -> ffdem.Model:
    """Defined by position only, so that a piece and the serial grid get the same model.

    Deformable blocks at x > 4.5 only: with two ranks (cut along x) rank 0's piece,
    halo included, holds rigid blocks alone and must still take the 12-DOF layout.
    """
    m = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    x = system.centroids
    m.set_deformable(x[:, 0] > 4.5, E=2e9, nu=0.3)
    m.fix(x[:, 2] < 0.5)
    m.prescribe(x[:, 2] > 3.0, (1e-4, 0.0, -2e-4))
    m.add_gravity(2500.0)
    m.add_force(
        np.ones(system.n_blocks, bool), 1e4 * np.c_[np.sin(x[:, 0]), np.cos(x[:, 1]), x[:, 2]]
    )
    b = system.boundary
    m.add_traction(
        b.normals[:, 0] > 0.5, lambda p: np.c_[-1e5 * (1 + p[:, 2]), 0 * p[:, 1], 0 * p[:, 2]]
    )
    return m


def distributed_floating(system: ffdem.BlockSystem) -> ffdem.Model:
    """No supports, calibrated deformable blocks everywhere, balanced x and z tractions."""
    m = ffdem.Model(system, ffdem.Elastic.from_continuum(3e10, 0.25, 1.0))
    m.set_deformable()
    n = system.boundary.normals
    for axis, p in ((0, -2e5), (2, 1e5)):
        for sign in (1, -1):
            m.add_traction(sign * n[:, axis] > 0.5, np.eye(3)[axis] * sign * p)
    return m


def pvtu_motion_error(path: Path, ref: dict) -> float:
    """Relative error of the .pvtu's vertex displacements against the serial affine field.

    Read back with VTK's own parallel reader on rank 0; ``block_id`` is the
    serial index, so the expected motion is ``u + θ × r + ε r`` of the serial
    solve at each written vertex.
    """
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    x = vtk_to_numpy(grid.GetPoints().GetData())
    pd = grid.GetPointData()
    b = vtk_to_numpy(pd.GetArray("block_id"))
    u = vtk_to_numpy(pd.GetArray("displacement"))
    rel = x - ref["centroids"][b]
    dofs = ref["dofs"][b]
    expected = (
        dofs[:, :3] + np.cross(dofs[:, 3:], rel) + np.einsum("kij,kj->ki", ref["strain"][b], rel)
    )
    assert len(np.unique(b)) == len(ref["dofs"])  # every block written once
    return float(np.abs(u - expected).max() / np.abs(expected).max())


def compare_distributed(name: str, build, solver: str, out: Path) -> dict:
    """Each rank solves its piece; its owned and halo blocks against the serial direct solve."""
    from mpi4py import MPI

    from ffdem.parallel import distributed_box_grid

    comm = MPI.COMM_WORLD
    piece = distributed_box_grid(DIST_SHAPE, DIST_SPACING, comm=comm)
    model = build(piece)
    res = ffdem.solve(model, method="petsc", petsc_solver=solver, tol=TOL)
    ref = None
    if comm.rank == 0:
        serial = ffdem.box_grid(DIST_SHAPE, DIST_SPACING)
        r = ffdem.solve(build(serial), method="direct", tol=1e-12)
        ref = {
            "dofs": r.dofs,
            "strain": r.strain,
            "stress": r.stress,
            "recovered": r.recovered_stress,
            "centroids": serial.centroids,
        }
    ref = comm.bcast(ref, root=0)
    pvtu = -1.0
    if solver == "mumps":  # the parallel output of the pieces shows the deformed blocks
        path = ffdem.write_pvtu(out / f"dist-{name}", model, res)
        comm.barrier()
        if comm.rank == 0:
            pvtu = pvtu_motion_error(path, ref)
    own = piece.owned_blocks
    g = piece.serial_ids[own]
    return {
        "dof_error": _rel(res.dofs[own], ref["dofs"][g]),
        "halo_dof_error": _rel(res.dofs, ref["dofs"][piece.serial_ids]),
        "strain_error": _rel(res.strain[own], ref["strain"][g]),
        "stress_error": _rel(res.stress[own], ref["stress"][g]),
        "recovered_error": _rel(res.recovered_stress[own], ref["recovered"][g]),
        "halo_nan": bool(
            np.isnan(res.stress[~piece.owned]).all()
            and np.isnan(res.recovered_stress[~piece.owned]).all()
        ),
        "residual": float(res.info["residual"]),
        "iterations": int(res.iterations),
        "distributed": bool(res.info.get("distributed", False)),
        "ranks": int(res.info["ranks"]),
        "local_deformable": int(model.deformable.sum()),
        "n_dofs": int(res.info["n_dofs"]),
        "n_global": int(piece.n_global),
        "pvtu_error": pvtu,
    }


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def main(out: Path) -> None:
    report: dict[str, dict[str, float | int | str | list[int]]] = {}
    refs: dict[str, ffdem.Result] = {}
    for scene, kind, part in RUNS:
        model = SCENES[scene]()
        if scene not in refs:
            refs[scene] = ffdem.solve(model, method="direct", tol=1e-12)
        ref = refs[scene]
        r = ffdem.solve(model, method="petsc", tol=TOL, petsc_solver=kind, partitioner=part)
        report[f"{scene}-{kind}-{part}"] = {
            "dof_error": _rel(r.dofs, ref.dofs),
            "strain_error": _rel(r.strain, ref.strain),
            "stress_error": _rel(r.stress, ref.stress),
            "recovered_error": _rel(r.recovered_stress, ref.recovered_stress),
            "normal_error": _rel(r.contact_normal_stress, ref.contact_normal_stress),
            "serial_residual": serial_residual(model, r),
            "petsc_residual": float(r.info["residual"]),
            "iterations": int(r.iterations),
            "ranks": int(r.info["ranks"]),
            "partitioner": str(r.info["partitioner"]),
            "owned_blocks": list(r.info["owned_blocks"]),
            "pc_type": str(r.info["pc_type"]),
            "n_blocks": int(model.system.n_blocks),
            "n_deformable": int(model.deformable.sum()),
            "rigid_strain_max": float(np.abs(r.strain[~model.deformable]).max(initial=0.0)),
        }
    for name, build in (("mixed", distributed_scene), ("floating", distributed_floating)):
        for solver in ("mumps", "gamg"):
            report[f"distributed-{name}-{solver}"] = compare_distributed(name, build, solver, out)
    (out / f"rank{rank()}.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(Path(sys.argv[1]))

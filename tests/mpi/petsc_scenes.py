"""Run under ``mpiexec -n P``: solve small scenes with method="petsc" and with the
serial direct solver on every rank, and write what rank r found to ``<out>/rank<r>.json``.

Used by tests/solvers/test_petsc.py; every rank checks its own (gathered) Result against
its own serial solve, so a rank with an incomplete result fails the test.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import scipy.sparse.linalg  # noqa: F401  (the serial reference below)
from scene_gauge import in_solve_gauge  # tests/mpi/scene_gauge.py, beside this script

import ffdem
from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern
from ffdem.parallel import rank

TOL = 1e-10


def fixed_scene() -> ffdem.Model:
    """Bottom fixed, top prescribed, random forces: constrained and prescribed DOFs."""
    s = ffdem.box_grid((6, 5, 4), (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.prescribe(z > z.max() - 1e-9, (1e-4, 0.0, -2e-4))
    rng = np.random.default_rng(3)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e4)
    return m


def floating_scene() -> ffdem.Model:
    """No supports, self-equilibrated tractions (squeezed along x and pulled along z)."""
    s = ffdem.box_grid((5, 4, 6), 0.5)
    m = ffdem.Model(s, ffdem.Elastic(4e10, 1.5e10))
    b = s.boundary
    for axis, p in ((0, -2e6), (2, 1e6)):
        faces = np.abs(np.abs(b.normals[:, axis]) - 1.0) < 1e-9
        m.add_traction(faces, lambda q, axis=axis, p=p: _normal_load(q, axis, p))
    return m


def _normal_load(q: np.ndarray, axis: int, p: float) -> np.ndarray:
    # The box spans [0, L]; the outward normal is −e on the low face and +e on the high one.
    side = np.where(q[:, axis] > q[:, axis].mean(), 1.0, -1.0) if len(q) else np.zeros(0)
    t = np.zeros_like(q)
    t[:, axis] = p * side
    return t


def partial_scene() -> ffdem.Model:
    """Roller supports: some DOFs of a block fixed, others free (no whole-block fixing)."""
    s = ffdem.box_grid((5, 5, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e9, 0.25, 1.0))
    x, y, z = s.centroids.T
    m.fix(z < z.min() + 1e-9, dofs=("uz",))
    m.fix(x < x.min() + 1e-9, dofs=("ux", "ry"))
    m.fix(y < y.min() + 1e-9, dofs=["uy"])
    m.add_gravity(2500.0)
    m.add_force(np.flatnonzero(z > z.max() - 1e-9), (2e5, -1e5, -3e5))
    return m


SCENES = {"fixed": fixed_scene, "floating": floating_scene, "partial": partial_scene}
RUNS = [
    ("fixed", "gamg", "auto"),
    ("fixed", "mumps", "auto"),
    ("fixed", "gamg", "rcb"),
    ("floating", "gamg", "auto"),
    ("partial", "gamg", "auto"),
    ("partial", "mumps", "rcb"),
    ("fixed", "sa", "auto"),
    ("partial", "sa", "rcb"),
]
#: ffdem's own levels (petsc_solver="sa") down to 10 block rows, so that these small
#: scenes have two or three of them.
SA_LEVELS = "-ffdem_sa_max_coarse 10"


def serial_residual(model: ffdem.Model, dofs: np.ndarray) -> float:
    """‖K_ff q_f − (F − K_fc q_c)‖ / ‖F − K_fc q_c‖ of a solution, in the serial matrix."""
    from ffdem.analyses.common import prepare

    setup = prepare(model)
    system = model.system
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    pat = stiffness_pattern(system)
    K = pat.to_csr(pat.fill(contact_stiffness(system, D)))
    free = setup.free_mask
    q = dofs.ravel().copy()
    if setup.plan.floating:
        # The result has zero mean rigid motion; the pinned block's DOFs are not 0
        # there, so compare in the gauge of the solve: subtract the pinned motion.
        from ffdem.analyses.supports import rigid_modes

        q = in_solve_gauge(q, rigid_modes(system), setup.plan.pinned_block, 6)
    b = setup.loads.ravel() - K @ np.where(free, 0.0, q)
    r = (K @ q - setup.loads.ravel())[free]
    return float(np.linalg.norm(r) / np.linalg.norm(b[free]))


def mohr_coulomb_tangent() -> dict[str, float | int | str]:
    """A nonsymmetric Mohr–Coulomb tangent (slipping points, ψ = 0 ≠ φ) solved by
    PetscSolver (GMRES + GAMG on all ranks) against SuperLU: the Newton loop's linear step."""
    import scipy.sparse.linalg as spla

    from ffdem.analyses.common import prepare
    from ffdem.assembly.joints import joint_response, tangent_stiffness
    from ffdem.laws.constitutive import SLIP, History, face_rotations, point_laws
    from ffdem.solvers.petsc import PetscSolver

    s = ffdem.box_grid((5, 4, 4), 1.0)
    kn, ks = 1e10, 5e9
    mc = ffdem.Model(s, ffdem.MohrCoulomb(kn, ks, friction_angle=30.0, cohesion=1e4))
    z = s.centroids[:, 2]
    mc.fix(z < z.min() + 1e-9)
    mc.prescribe(z > z.max() - 1e-9, (1e-4, 5e-5, -3e-4))
    # A trial state: the elastic answer to the same supports, far past the joints' strength.
    el = ffdem.Model(s, ffdem.Elastic(kn, ks))
    el.fix(z < z.min() + 1e-9)
    el.prescribe(z > z.max() - 1e-9, (1e-4, 5e-5, -3e-4))
    dofs = ffdem.solve(el, backend="superlu").dofs
    law = point_laws(mc.laws, mc.law_index, s)
    R = face_rotations(s)
    resp = joint_response(s, law, dofs, History.initial(len(s.contacts.qp_weights)), R)
    setup = prepare(mc)
    red = stiffness_pattern(s).reduced_blocks(setup.free_mask)
    K = red.matrix(tangent_stiffness(s, law, resp.local, R)).tocsr()
    rng = np.random.default_rng(11)
    b = rng.normal(size=K.shape[0]) * 1e3
    b[~red.keep.ravel()] = 0.0
    ref = spla.splu(K.tocsc()).solve(b)
    solver = PetscSolver(s, free=red.dofs, symmetric=False, tol=1e-9)
    solver.factorize(K)
    x = solver.solve(b)
    # A second factorize with the same pattern (as the next Newton iteration).
    solver.factorize(K * 1.5)
    x2 = solver.solve(b)
    return {
        "slip_points": int(np.sum(resp.local.state == SLIP)),
        "asymmetry": float(abs(K - K.T).max() / abs(K).max()),
        "error": float(np.abs(x - ref).max() / np.abs(ref).max()),
        "error_refactor": float(np.abs(x2 * 1.5 - ref).max() / np.abs(ref).max()),
        "setups": int(solver.n_setups),
        "ksp_type": str(solver.info["ksp_type"]),
        "iterations": int(solver.info["iterations"]),
    }


def mohr_coulomb_newton() -> dict[str, float | int | str]:
    """A whole Newton solve with method='petsc' against the serial Newton solve."""
    # Two sheared boxes side by side, pushed by different amounts under a normal load.
    s = ffdem.box_grid((2, 1, 2), 1.0)
    law = ffdem.MohrCoulomb(
        kn=1e10, ks=1e9, friction_angle=35, cohesion=5e4, tensile_strength=1e6, dilation_angle=5
    )
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    top = s.cell_sets["boundary+z"]
    m.fix(top, ["uy", "rx", "ry", "rz"])
    m.prescribe(top, lambda x: np.column_stack([1e-3 * x[:, 0], 0 * x[:, 0], 0 * x[:, 0]]),
                dofs=["ux"])  # fmt: skip
    m.add_force(top, (0.0, 0.0, -1e5))
    ref = ffdem.solve(m, steps=5, tangent="full")
    got = ffdem.solve(m, method="petsc", steps=5, tol=1e-8, krylov_tol=1e-11)
    return {
        "dof_error": float(np.abs(got.dofs - ref.dofs).max() / np.abs(ref.dofs).max()),
        "slipping_contacts": int(np.sum(got.contact_state == 1)),
        "slipping_ref": int(np.sum(ref.contact_state == 1)),
        "tangent": str(got.history[-1]["tangent"]),
        "load_factor": float(got.load_factor),
    }


def main(out: Path) -> None:
    report: dict[str, dict[str, float | int | str | list[int]]] = {}
    report["mohr-coulomb-tangent"] = dict(mohr_coulomb_tangent())
    report["mohr-coulomb-newton"] = dict(mohr_coulomb_newton())
    for scene, kind, part in RUNS:
        model = SCENES[scene]()
        ref = ffdem.solve(model, backend="superlu")
        opts = SA_LEVELS if kind == "sa" else None
        r = ffdem.solve(model, method="petsc", tol=TOL, petsc_solver=kind, partitioner=part,
                        petsc_options=opts)  # fmt: skip
        scale = float(np.abs(ref.dofs).max())
        sscale = float(np.abs(ref.stress).max())
        report[f"{scene}-{kind}-{part}"] = {
            "dof_error": float(np.abs(r.dofs - ref.dofs).max() / scale),
            "stress_error": float(np.abs(r.stress - ref.stress).max() / sscale),
            "normal_error": float(
                np.abs(r.contact_normal_stress - ref.contact_normal_stress).max()
                / np.abs(ref.contact_normal_stress).max()
            ),
            "serial_residual": serial_residual(model, r.dofs),
            "iterations": int(r.iterations),
            "ranks": int(r.info["ranks"]),
            "partitioner": str(r.info["partitioner"]),
            "owned_blocks": list(r.info["owned_blocks"]),
            "pc_type": str(r.info["pc_type"]),
            "n_blocks": int(model.system.n_blocks),
            "levels": (r.info.get("hierarchy") or {}).get("block_rows"),
        }
    # Output: every rank asks for a file of its own name; only rank 0's may appear.
    ffdem.write_vtu(out / f"scene_rank{rank()}.vtu", model, r)
    (out / f"rank{rank()}.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(Path(sys.argv[1]))

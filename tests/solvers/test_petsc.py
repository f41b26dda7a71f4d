"""PETSc (MPI) back end: method="petsc" against the serial direct solve, PetscSolver, partitions.

The MPI checks run ``mpiexec -n 2`` on tests/mpi/petsc_scenes.py in a subprocess.
Without petsc4py (or mpiexec) they are skipped with the reason, except when
``FFDEM_REQUIRE_PETSC=1`` (set by .ci/run, whose `make test` installs PETSc):
then a missing PETSc fails instead of hiding the tests.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import loaded_model

import ffdem
from ffdem.parallel import contiguous_layout, is_root, rank, rcb
from ffdem.solvers.petsc import PETSC_SOLVERS, parse_options

ROOT = Path(__file__).resolve().parents[2]


def _model(shape=(5, 4, 3)) -> ffdem.Model:
    return loaded_model(shape, seed=7)


# ---------------------------------------------------------------- MPI (2 ranks)

#: Relative agreement asked of the iterative solution (solved to a relative residual
#: of 1e-10, so the error is bounded by κ·1e-10; κ of these small scenes is < 1e3).
ITERATIVE_AGREEMENT = 1e-7
DIRECT_AGREEMENT = 1e-12


@pytest.fixture(scope="module")
def mpi_report(petsc: None, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("mpi")
    # A clean MPI environment: this pytest process may itself be an MPI singleton
    # (an in-process PETSc test ran first), whose variables would confuse mpiexec.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = [
        "mpiexec",
        "--allow-run-as-root",
        "--oversubscribe",
        "-n",
        "2",
        "-x",
        "PYTHONPATH",
        sys.executable,
        str(ROOT / "tests" / "mpi" / "petsc_scenes.py"),
        str(out),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    reports = {r: json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)}
    reports["files"] = sorted(p.name for p in out.glob("*.vtu"))
    return reports


RUNS = [
    "fixed-gamg-auto",
    "fixed-mumps-auto",
    "fixed-gamg-rcb",
    "floating-gamg-auto",
    "partial-gamg-auto",
    "partial-mumps-rcb",
    "fixed-sa-auto",
    "partial-sa-rcb",
]


@pytest.mark.parametrize("run", RUNS)
@pytest.mark.parametrize("r", [0, 1])
def test_mpi_matches_serial_direct(mpi_report: dict, run: str, r: int) -> None:
    """On both ranks, the gathered 2-rank PETSc result equals the serial direct one."""
    got = mpi_report[r][run]
    assert got["ranks"] == 2
    assert got["partitioner"] == ("rcb" if run.endswith("rcb") else "ptscotch")
    assert sum(got["owned_blocks"]) == got["n_blocks"] and min(got["owned_blocks"]) > 0
    # The solver tolerance, measured in the serial matrix.
    assert got["serial_residual"] <= 1e-10
    bound = DIRECT_AGREEMENT if "mumps" in run else ITERATIVE_AGREEMENT
    for key in ("dof_error", "stress_error", "normal_error"):
        assert got[key] <= bound, (key, got[key])
    if "gamg" in run:
        assert got["pc_type"] == "gamg" and 1 <= got["iterations"] <= 20
    if "-sa-" in run:  # ffdem's own levels, down to 10 block rows (petsc_scenes.SA_LEVELS)
        assert got["pc_type"] == "mg" and 1 <= got["iterations"] <= 20
        assert got["levels"][0] == got["n_blocks"] and len(got["levels"]) >= 2


def test_mpi_only_rank0_writes(mpi_report: dict) -> None:
    # rank 0 writes its three files (blocks, contacts, contact points); other ranks none
    assert mpi_report["files"] == [
        "scene_rank0.vtu",
        "scene_rank0_contacts.vtu",
        "scene_rank0_points.vtu",
    ]


# ---------------------------------------------------------------- in-process (1 rank)


@pytest.mark.parametrize("kind", PETSC_SOLVERS)
def test_single_rank_matches_direct(petsc: None, kind: str) -> None:
    m = _model()
    top = m.system.centroids[:, 2] > m.system.centroids[:, 2].max() - 1e-9
    m.prescribe(top, (0.0, 2e-4, -1e-4))
    ref = ffdem.solve(m, backend="superlu")
    r = ffdem.solve(m, method="petsc", tol=1e-10, petsc_solver=kind)
    bound = DIRECT_AGREEMENT if kind == "mumps" else ITERATIVE_AGREEMENT
    np.testing.assert_allclose(r.dofs, ref.dofs, rtol=0, atol=bound * abs(ref.dofs).max())
    assert r.info["method"] == "petsc" and r.info["ranks"] == 1
    assert r.info["residual"] <= 1e-10
    for key in ("partition", "assemble", "setup", "solve", "total"):
        assert r.timings[key] >= 0.0


def test_options_pass_through(petsc: None) -> None:
    """petsc_options reach the KSP, and do not leak into the next solve."""
    m = _model()
    r = ffdem.solve(m, method="petsc", petsc_options={"ksp_type": "gmres", "pc_type": "jacobi"})
    assert (r.info["ksp_type"], r.info["pc_type"]) == ("gmres", "jacobi")
    r2 = ffdem.solve(m, method="petsc", petsc_solver="gamg")
    assert (r2.info["ksp_type"], r2.info["pc_type"]) == ("cg", "gamg")
    # The default ("auto") on rigid blocks is ffdem's own hierarchy; this model is within
    # its coarsest size, so the PC is the coarse LU itself.
    r4 = ffdem.solve(m, method="petsc")
    assert (r4.info["ksp_type"], r4.info["pc_type"]) == ("cg", "redundant")
    r3 = ffdem.solve(m, method="petsc", petsc_options="-ksp_type bcgs -pc_type none")
    assert (r3.info["ksp_type"], r3.info["pc_type"]) == ("bcgs", "none")
    np.testing.assert_allclose(r3.dofs, r2.dofs, rtol=0, atol=1e-6 * abs(r2.dofs).max())
    # -ksp_rtol replaces tol (no prescribed DOFs here: PETSc's ‖b‖ is the free rhs).
    r4 = ffdem.solve(m, method="petsc", tol=1e-6, petsc_options={"ksp_rtol": 1e-12})
    assert r4.info["residual"] <= 1e-12 < r2.info["residual"]


def test_diverged_ksp_is_a_solver_error(petsc: None) -> None:
    m = _model()
    with pytest.raises(ffdem.SolverError, match="KSP reason DIVERGED_MAX_IT"):
        ffdem.solve(m, method="petsc", max_it=2, petsc_options={"pc_type": "none"})


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"petsc_solver": "hypre-magic"}, "unknown PETSc solver type 'hypre-magic'"),
        ({"partitioner": "metis"}, "unknown partitioner 'metis'"),
        ({"petsc_options": 3}, "petsc_options must be a dict"),
        ({"petsc_options": "1e-3 -ksp_rtol"}, "'1e-3' is not preceded"),
        ({"max_it": 0}, "max_it"),
        ({"backend": "cholmod"}, r"unknown solve options \['backend'\]"),
    ],
)
def test_bad_input(petsc: None, opts: dict, match: str) -> None:
    with pytest.raises(ffdem.InputError, match=match):
        ffdem.solve(_model((2, 2, 2)), method="petsc", **opts)


def test_unbalanced_floating_model_is_an_input_error(petsc: None) -> None:
    s = ffdem.box_grid((3, 3, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.add_force([0], (1e3, 0.0, 0.0))
    with pytest.raises(ffdem.InputError, match="not self-equilibrated"):
        ffdem.solve(m, method="petsc")


def test_petsc_solver_reuses_setup_for_new_values(petsc: None) -> None:
    """PetscSolver on a condensed SciPy matrix: same answers as direct; one setup per pattern."""
    from conftest import global_K

    from ffdem.solvers.petsc import PetscSolver

    m = _model()
    K, _ = global_K(m)
    free = np.flatnonzero(~m.constrained.ravel())
    Kff = K[free][:, free].tocsr()
    b = m.loads.ravel()[free]
    solver = PetscSolver(m.system, free=free, tol=1e-11)
    solver.factorize(Kff)
    x1 = solver.solve(b)
    ref1 = ffdem.solve(m, backend="superlu").dofs.ravel()[free]
    np.testing.assert_allclose(x1, ref1, rtol=0, atol=1e-8 * abs(ref1).max())
    # New values in the same pattern (a stiffer half), as a Newton tangent would bring.
    m.set_law(np.arange(m.system.contacts.n_contacts // 2), ffdem.Elastic(5e9, 1e9))
    K2, _ = global_K(m)
    Kff2 = K2[free][:, free].tocsr()
    assert np.array_equal(Kff2.indices, Kff.indices)
    solver.factorize(Kff2)
    x2 = solver.solve(b)
    ref2 = ffdem.solve(m, backend="superlu").dofs.ravel()[free]
    np.testing.assert_allclose(x2, ref2, rtol=0, atol=1e-8 * abs(ref2).max())
    assert solver.n_setups == 1
    assert solver.info["iterations"] >= 1
    X = solver.solve(np.column_stack([b, 2 * b]))
    np.testing.assert_allclose(X[:, 1], 2 * X[:, 0], rtol=1e-6, atol=1e-12)


def test_petsc_solver_rejects_bad_input(petsc: None) -> None:
    from ffdem.solvers.petsc import PetscSolver

    m = _model((2, 2, 2))
    with pytest.raises(ffdem.InputError, match="unknown PETSc solver type"):
        PetscSolver(m.system, solver="cg")
    s = PetscSolver(m.system)
    import scipy.sparse as sp

    with pytest.raises(ffdem.InputError, match="does not match"):
        s.factorize(sp.identity(5, format="csr"))
    with pytest.raises(ffdem.SolverError, match="factorize"):
        PetscSolver(m.system).solve(np.zeros(m.system.n_dofs))


# ---------------------------------------------------------------- no PETSc needed


def test_parse_options() -> None:
    assert parse_options("-ksp_rtol 1e-9 -ksp_monitor -pc_gamg_threshold -0.5") == {
        "ksp_rtol": "1e-9",
        "ksp_monitor": "",
        "pc_gamg_threshold": "-0.5",
    }
    assert parse_options({"-ksp_view": None, "pc_gamg_reuse_interpolation": True, "x": 2}) == {
        "ksp_view": "",
        "pc_gamg_reuse_interpolation": "",
        "x": "2",
    }
    assert parse_options(None) == {}


def test_rcb_balances_and_is_compact() -> None:
    s = ffdem.box_grid((8, 6, 5), 1.0)
    for p in (1, 2, 3, 5, 8):
        lab = rcb(s.centroids, p)
        counts = np.bincount(lab, minlength=p)
        assert counts.sum() == s.n_blocks and counts.max() - counts.min() <= 3
    lab = rcb(s.centroids, 2)
    # Two parts of an 8 × 6 × 5 box: cut across the longest (x) axis.
    assert np.all(s.centroids[lab == 0, 0] < s.centroids[lab == 1, 0].min())
    with pytest.raises(ffdem.InputError):
        rcb(s.centroids, 0)


def test_contiguous_layout() -> None:
    lab = np.array([1, 0, 1, 2, 0, 2, 2])
    lay = contiguous_layout(lab, 3)
    assert lay.offsets.tolist() == [0, 2, 4, 7]
    assert lay.order.tolist() == [1, 4, 0, 2, 3, 5, 6]
    assert np.array_equal(lay.new_of_old[lay.order], np.arange(7))
    assert lay.owned(2) == (4, 7)
    with pytest.raises(ffdem.InputError):
        contiguous_layout(lab, 2)


def test_rank_from_launcher_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "mpi4py.MPI", raising=False)
    for var in ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK", "SLURM_PROCID"):
        monkeypatch.delenv(var, raising=False)
    assert rank() == 0 and is_root()
    monkeypatch.setenv("PMI_RANK", "3")
    assert rank() == 3 and not is_root()


def test_write_vtu_is_a_no_op_off_rank0(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "mpi4py.MPI", raising=False)
    monkeypatch.setenv("OMPI_COMM_WORLD_RANK", "1")
    m = _model((2, 2, 2))
    out, cout = ffdem.write_vtu(tmp_path / "x", m)
    assert out.name == "x.vtu" and cout.name == "x_contacts.vtu"
    assert not out.exists() and not cout.exists()


def test_petsc_solver_takes_the_block_reduced_bsr_matrix(petsc: None) -> None:
    """The AMG/Newton path's block-reduced BSR K (identity on constrained DOFs) works too."""
    from ffdem.assembly import assemble, contact_stiffness, face_frame_D, stiffness_pattern
    from ffdem.solvers.petsc import PetscSolver

    m = _model()
    x = m.system.centroids[:, 0]
    m.fix(x < x.min() + 1e-9, dofs=("ux",))  # partly constrained blocks stay in the matrix
    system = m.system
    kn, ks = m.spring_stiffness()
    K = assemble(system, contact_stiffness(system, face_frame_D(system.contacts.normals, kn, ks)))
    red = stiffness_pattern(system).reduced_blocks(~m.constrained.ravel())
    A = red.matrix(K)
    rows = red.dofs
    b = np.where(red.keep.ravel(), m.loads.ravel()[rows], 0.0)
    solver = PetscSolver(system, free=rows, tol=1e-11)
    solver.factorize(A, near_nullspace=np.ones((len(rows), 1)))
    got = solver.solve(b)
    ref = ffdem.solve(m, backend="superlu").dofs.ravel()[rows]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8 * abs(ref).max())


def test_command_line_options_win(petsc: None, tmp_path: Path) -> None:
    """PETSc options on the script's command line override ffdem's defaults and
    ``petsc_options`` (PETSc is initialised from ``sys.argv``)."""
    script = tmp_path / "cli.py"
    script.write_text(
        "import numpy as np, ffdem\n"
        "s = ffdem.box_grid((3, 3, 3), 1.0)\n"
        "m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))\n"
        "m.fix(s.centroids[:, 2] < 1.0)\n"
        "m.add_gravity(2000.0)\n"
        "r = ffdem.solve(m, method='petsc', petsc_options={'ksp_type': 'bcgs'})\n"
        "print('KSP', r.info['ksp_type'], r.info['pc_type'])\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, str(script), "-ksp_type", "gmres", "-pc_type", "jacobi"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "KSP gmres jacobi" in proc.stdout


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_mohr_coulomb_tangent(mpi_report: dict, r: int) -> None:
    """Newton's linear step on 2 ranks: a nonsymmetric Mohr–Coulomb tangent (slipping
    points, ψ = 0 ≠ φ) solved by PetscSolver (GMRES + GAMG) equals SuperLU's answer,
    and a refactorisation with the same pattern reuses the setup."""
    got = mpi_report[r]["mohr-coulomb-tangent"]
    assert got["slip_points"] > 0 and got["asymmetry"] > 1e-3
    assert got["ksp_type"] == "gmres" and got["setups"] == 1
    # Solved to a relative residual of 1e-9; the error is bounded by κ·1e-9.
    assert got["error"] <= 1e-6 and got["error_refactor"] <= 1e-6


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_mohr_coulomb_newton(mpi_report: dict, r: int) -> None:
    """A whole incremental Newton solve on 2 ranks (tangent solves in PETSc) reaches
    λ = 1 with the same slipping contacts and DOFs as the serial Newton solve; the
    Newton tolerance (1e-8 force ratio) bounds the difference."""
    got = mpi_report[r]["mohr-coulomb-newton"]
    assert got["load_factor"] == 1.0
    assert got["slipping_contacts"] == got["slipping_ref"] > 0
    assert got["dof_error"] < 1e-6


def test_baij_matrix_is_converted_in_place_not_copied(petsc: None) -> None:
    """A BAIJ matrix becomes the one AIJ matrix of both CG and GAMG: no copy is held.

    Why: docs/scaling.md counts one matrix per rank during GAMG's set-up and
    CG; a second (BAIJ) copy would be 2 kB per owned block more, and the
    per-rank memory figures would no longer hold.
    """
    from petsc4py import PETSc

    from ffdem.solvers.petsc import KrylovSolve, create_baij

    n = 4
    indptr = np.arange(n + 1)
    values = np.stack([np.eye(6) * (i + 2.0) for i in range(n)])
    A = create_baij(PETSc, PETSc.COMM_SELF, n, indptr, np.arange(n), values)
    assert "baij" in A.getType()
    ksp = KrylovSolve(A, "gamg", {}, 1e-10, near_null=np.tile(np.eye(6), (n, 1)))
    amat, pmat = ksp.ksp.getOperators()
    assert "baij" not in A.getType() and A.getType().endswith("aij")
    assert amat.handle == pmat.handle == A.handle

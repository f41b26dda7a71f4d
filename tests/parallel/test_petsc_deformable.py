"""method="petsc" on models with deformable (constant-strain) blocks: 12 DOFs per block.

The gold reference is the serial direct solve of the same 12-DOF system
(ffdem/analyses/deformable.py). The MPI checks run ``mpiexec -n 1`` and
``-n 2`` on tests/mpi/petsc_deformable_scenes.py in a subprocess (skipped
without petsc4py or mpiexec, failed under ``FFDEM_REQUIRE_PETSC=1``, as in
tests/solvers/test_petsc.py). The local 12 × 12 block rows are checked against the
serial matrix without MPI, for several "ranks" in one process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ffdem
from ffdem.analyses.dofs import block_elasticity
from ffdem.analyses.petsc.replicated import local_modes
from ffdem.assembly import deformable as dfm
from ffdem.assembly import face_frame_D
from ffdem.parallel import distributed_box_grid
from ffdem.parallel.partition import contiguous_layout, rcb
from ffdem.parallel.rows import layout_block_rows

ROOT = Path(__file__).resolve().parents[2]

#: MUMPS is a direct solve: the two results agree to rounding.
DIRECT_AGREEMENT = 1e-12
#: GAMG-CG is solved to a relative residual of 1e-10; the error is bounded by κ·1e-10,
#: and κ of these small scenes is < 1e3 (measured errors: 1e-12 to 2e-10).
ITERATIVE_AGREEMENT = 1e-7


def _mixed(shape=(4, 3, 3)) -> ffdem.Model:
    """Rigid (x < 1.5) and deformable blocks, base fixed, top prescribed, random forces."""
    s = ffdem.box_grid(shape, (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.set_deformable(s.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.prescribe(z > z.max() - 1e-9, (1e-4, 0.0, -2e-4))
    rng = np.random.default_rng(5)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 2e5)
    return m


# ---------------------------------------------------------------- without MPI


@pytest.mark.parametrize("nparts", [1, 2, 3])
def test_local_rows_match_the_serial_deformable_stiffness(nparts: int) -> None:
    """Every rank's 12 × 12 block rows, stacked, are the serial K in the new numbering.

    Why: a rank assembles only the contacts touching its blocks, plus V C on
    its own strain DOFs; a contact dropped, a half of the 24 × 24 matrix put
    in the wrong place, or C given to the wrong (renumbered) block would
    change the rows where the serial tests cannot see it.
    """
    m = _mixed()
    s = m.system
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    C = block_elasticity(m)
    K = dfm.assemble(s, D, C).toarray()
    layout = contiguous_layout(rcb(s.centroids, nparts), nparts, "rcb")
    assert nparts == 1 or not np.array_equal(layout.order, np.arange(s.n_blocks))
    dof_old = (12 * layout.order[:, None] + np.arange(12)).ravel()
    K_new = K[np.ix_(dof_old, dof_old)]
    import scipy.sparse as sp

    rows = []
    for r in range(nparts):
        lo, hi = layout.owned(r)
        indptr, indices, values = layout_block_rows(s, D, m.layout(), layout.new_of_old, lo, hi)
        for i in range(hi - lo):
            assert np.all(np.diff(indices[indptr[i] : indptr[i + 1]]) > 0)  # sorted, unique
        shape = (12 * (hi - lo), 12 * s.n_blocks)
        rows.append(sp.bsr_matrix((values, indices, indptr), shape=shape).toarray())
    np.testing.assert_allclose(np.vstack(rows), K_new, rtol=0, atol=1e-13 * np.abs(K).max())


def test_near_nullspace_is_the_rigid_modes_with_zero_strain() -> None:
    """The GAMG near-null vectors are in the null space of the free model's K.

    Why: the modes must move the rigid DOFs as a rigid body and leave the
    strains at zero; K B = 0 for the unsupported 12-DOF stiffness checks both.
    """
    m = _mixed()
    s = m.system
    kn, ks = m.spring_stiffness()
    K = dfm.assemble(s, face_frame_D(s.contacts.normals, kn, ks), block_elasticity(m))
    B = local_modes(s, np.arange(s.n_blocks), 12)
    assert B.shape == (12 * s.n_blocks, 6)
    assert np.all(B.reshape(-1, 12, 6)[:, 6:] == 0.0)
    assert np.linalg.matrix_rank(B) == 6
    KB = K @ B
    assert np.abs(KB).max() < 1e-10 * abs(K).max() * np.abs(B).max()


def test_distributed_piece_with_deformable_blocks_needs_petsc() -> None:
    """A deformable rank's piece solved by a serial method is refused (it would be alone)."""
    piece = distributed_box_grid((4, 3, 3), 1.0, rank=0, size=2)
    model = ffdem.Model(piece, ffdem.Elastic.from_continuum(1e9, 0.25, 1.0))
    model.fix(piece.centroids[:, 2] < 0.5)
    model.set_deformable()
    for method in ("direct", "amg"):
        with pytest.raises(ffdem.InputError, match="method='petsc'"):
            ffdem.solve(model, method=method)
    with pytest.raises(ffdem.InputError, match="cut for"):  # a distributed solve, one rank
        ffdem.solve(model, method="explicit")


def test_distributed_piece_with_initial_stress_is_refused(petsc: None) -> None:
    """An in-situ stress on a distributed model is not supported yet: InputError, by name."""
    piece = distributed_box_grid((2, 2, 3), 1.0)
    model = ffdem.Model(piece, ffdem.Elastic.from_continuum(1e9, 0.25, 1.0))
    model.fix(piece.centroids[:, 2] < 1.0)
    model.set_initial_stress(np.zeros((3, 3)))
    with pytest.raises(ffdem.InputError, match="in-situ stress"):
        ffdem.solve(model, method="petsc")


# ---------------------------------------------------------------- in-process (1 rank)


@pytest.mark.parametrize("kind", ["mumps", "gamg"])
def test_single_rank_matches_direct(petsc: None, kind: str) -> None:
    """One rank, in this process: PETSc's result is the serial direct one (strains and the
    face-traction read-out too: the replicated path builds its result like the serial one)."""
    m = _mixed()
    ref = ffdem.solve(m, method="direct", tol=1e-12)
    r = ffdem.solve(m, method="petsc", tol=1e-10, petsc_solver=kind)
    bound = DIRECT_AGREEMENT if kind == "mumps" else ITERATIVE_AGREEMENT
    np.testing.assert_allclose(r.dofs, ref.dofs, rtol=0, atol=bound * abs(ref.dofs).max())
    np.testing.assert_allclose(r.strain, ref.strain, rtol=0, atol=bound * abs(ref.strain).max())
    np.testing.assert_allclose(r.stress, ref.stress, rtol=0, atol=bound * abs(ref.stress).max())
    assert r.recovered_stress is not None and ref.recovered_stress is not None
    atol = bound * abs(ref.recovered_stress).max()
    np.testing.assert_allclose(r.recovered_stress, ref.recovered_stress, rtol=0, atol=atol)
    assert r.info["method"] == "petsc" and r.info["ranks"] == 1
    assert r.info["n_dofs"] == 12 * m.system.n_blocks
    assert r.info["residual"] <= 1e-10
    assert np.all(r.strain[~m.deformable] == 0.0)


def test_rigid_model_with_initial_stress_solves_with_petsc(petsc: None) -> None:
    """A rigid-block model with an in-situ stress takes the 12-DOF path, PETSc included."""
    s = ffdem.box_grid((2, 2, 4), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.25, 1.0))
    m.fix(s.centroids[:, 2] < 1.0)
    m.fix(np.arange(s.n_blocks), ["ux", "uy", "rx", "ry", "rz"])
    m.add_gravity(2500.0)
    m.set_initial_stress(lambda p: np.einsum("q,ij->qij", 2500 * 9.81 * (p[:, 2] - 4), np.eye(3)))
    m.add_force([s.n_blocks - 1], (0.0, 0.0, -1e5))
    ref = ffdem.solve(m, method="direct", tol=1e-12)
    r = ffdem.solve(m, method="petsc", tol=1e-12, petsc_solver="mumps")
    np.testing.assert_allclose(r.dofs, ref.dofs, rtol=0, atol=1e-12 * abs(ref.dofs).max())
    np.testing.assert_allclose(r.contact_normal_stress, ref.contact_normal_stress, rtol=1e-12)


# ---------------------------------------------------------------- MPI (1 and 2 ranks)


@pytest.fixture(scope="module", params=[1, 2], ids=["1-rank", "2-ranks"])
def mpi_report(petsc: None, request: pytest.FixtureRequest, tmp_path_factory) -> dict:
    ranks = int(request.param)
    out = tmp_path_factory.mktemp(f"mpi{ranks}")
    # A clean MPI environment (this pytest process may be an MPI singleton already).
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    script = ROOT / "tests" / "mpi" / "petsc_deformable_scenes.py"
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks),
           "-x", "PYTHONPATH", sys.executable, str(script), str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    reports = {r: json.loads((out / f"rank{r}.json").read_text()) for r in range(ranks)}
    return {"ranks": ranks, "reports": reports}


RUNS = [
    "mixed-mumps-auto",
    "mixed-gamg-auto",
    "mixed-gamg-rcb",
    "floating-gamg-auto",
    "floating-mumps-rcb",
    "confined-mumps-auto",
    "confined-gamg-auto",
    "insitu-gamg-auto",
]


@pytest.mark.parametrize("run", RUNS)
def test_mpi_matches_serial_direct(mpi_report: dict, run: str) -> None:
    """On every rank, the gathered PETSc result equals the serial direct one.

    Mixed rigid/deformable (supports and prescribed motion), floating with
    calibrated bonding springs, a confined column (fixed strain components)
    and an in-situ state with a push; MUMPS and GAMG, both partitioners. The
    fields compared include ``recovered_stress`` (built as on the serial path).
    """
    ranks = mpi_report["ranks"]
    for r, report in mpi_report["reports"].items():
        got = report[run]
        assert got["ranks"] == ranks, r
        assert sum(got["owned_blocks"]) == got["n_blocks"] and min(got["owned_blocks"]) > 0
        if ranks > 1:
            assert got["partitioner"] == ("rcb" if run.endswith("rcb") else "ptscotch")
        assert got["serial_residual"] <= 1e-10  # the tolerance, in the serial 12-DOF matrix
        bound = DIRECT_AGREEMENT if "mumps" in run else ITERATIVE_AGREEMENT
        for key in ("dof_error", "strain_error", "stress_error", "recovered_error", "normal_error"):
            assert got[key] <= bound, (r, key, got[key])
        assert got["rigid_strain_max"] == 0.0  # rigid blocks keep zero strain
        if "gamg" in run:
            assert got["pc_type"] == "gamg" and 1 <= got["iterations"] <= 40
        else:
            assert got["pc_type"] == "cholesky"


DISTRIBUTED_RUNS = [
    f"distributed-{scene}-{solver}"
    for scene in ("mixed", "floating")
    for solver in ("mumps", "gamg")
]


@pytest.mark.parametrize("run", DISTRIBUTED_RUNS)
def test_mpi_distributed_model_matches_serial_direct(mpi_report: dict, run: str) -> None:
    """A distributed model (each rank holds its piece) with deformable blocks.

    Every rank's owned and halo blocks equal the serial direct solve of the
    whole grid (``recovered_stress`` included); halo stresses are NaN (not
    claimed); the ``.pvtu`` of the pieces warps every vertex by the serial
    solve's affine field u + θ × r + ε r.
    In the mixed scene rank 0's piece has no deformable block at all on two
    ranks: it must still build 12-DOF rows, or the ranks disagree on the matrix.
    """
    ranks = mpi_report["ranks"]
    for r, report in mpi_report["reports"].items():
        got = report[run]
        assert got["distributed"] and got["ranks"] == ranks, r
        assert got["n_dofs"] == 12 * got["n_global"]
        assert got["residual"] <= 1e-10
        assert got["halo_nan"] or ranks == 1
        bound = DIRECT_AGREEMENT if "mumps" in run else ITERATIVE_AGREEMENT
        for key in (
            "dof_error",
            "halo_dof_error",
            "strain_error",
            "stress_error",
            "recovered_error",
        ):
            assert got[key] <= bound, (r, key, got[key])
    if "mumps" in run:  # rank 0 read the .pvtu of the pieces back with VTK
        assert 0.0 <= mpi_report["reports"][0][run]["pvtu_error"] <= 1e-12
    if ranks == 2 and run.startswith("distributed-mixed"):
        assert mpi_report["reports"][0][run]["local_deformable"] == 0
        assert mpi_report["reports"][1][run]["local_deformable"] > 0

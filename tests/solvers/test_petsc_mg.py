"""ffdem's distributed smoothed aggregation (``petsc_solver="sa"``), on one rank without MPI.

Why: the set-up's fast paths (the fused rectangular Galerkin kernel, the
halo-stacked prolongator, the ranks' share of the coarse rows) each have a
scipy product as gold reference here; the two-rank exchanges are checked
against the serial products in ``tests/mpi/distributed_scenes.py``
(``test_mpi_sa_products_equal_the_serial_ones``). A stand-in communicator of
one rank lets these run in the serial install (numba needed, no PETSc).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("numba")

import ffdem  # noqa: E402
from ffdem.analyses.common import elastic_springs  # noqa: E402
from ffdem.assembly.nullspace import near_nullspace  # noqa: E402
from ffdem.errors import InputError  # noqa: E402
from ffdem.parallel.rows import block_rows  # noqa: E402
from ffdem.solvers import petsc_mg  # noqa: E402
from ffdem.solvers.amg_setup import tentative_prolongator  # noqa: E402


class OneRank:
    """The mpi4py calls of the set-up, for a communicator of one rank."""

    def Get_size(self) -> int:  # noqa: N802 - mpi4py's names
        return 1

    def Get_rank(self) -> int:  # noqa: N802
        return 0

    def alltoall(self, x: list) -> list:
        return list(x)

    def allgather(self, x: Any) -> list:
        return [x]

    def allreduce(self, x: Any, op: Any = None) -> Any:
        return x


def _rows(shape=(7, 6, 5)) -> tuple[petsc_mg.Rows, np.ndarray]:
    system = ffdem.box_grid(shape, (1.0, 1.1, 0.9))
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.25, 1.0))
    n = system.n_blocks
    ip, ij, iv = block_rows(system, elastic_springs(model), np.arange(n), 0, n, n)
    rows = petsc_mg.Rows(ip, ij.astype(np.int64), iv, np.array([0, n]), n)
    return rows, near_nullspace(system, np.arange(n))


def _bsr(rows: petsc_mg.Rows) -> sp.bsr_matrix:
    return sp.bsr_matrix(
        (rows.values, rows.cols, rows.indptr), shape=(6 * rows.n_rows(), 6 * rows.n_cols)
    )


def test_local_galerkin_equals_scipy_on_a_rectangular_piece() -> None:
    """``Rᵀ A P`` with A of k owned rows and k + h columns (a rank's rows with a halo),
    P's rows at A's columns and R's at A's rows: the fused kernel against scipy."""
    rng = np.random.default_rng(3)
    k, h, m = 40, 9, 13

    def rand(nr: int, nc: int, density: float) -> sp.bsr_matrix:
        pattern = sp.random(nr, nc, density=density, random_state=rng, format="csr")
        pattern.sort_indices()
        data = rng.standard_normal((pattern.nnz, 6, 6))
        return sp.bsr_matrix((data, pattern.indices, pattern.indptr), shape=(6 * nr, 6 * nc))

    A, P = rand(k, k + h, 0.15), rand(k + h, m, 0.2)
    R = rand(k, m, 0.2)
    got = petsc_mg.local_galerkin(A, P, R)
    ref = (R.T @ (A @ P)).toarray()
    np.testing.assert_allclose(got.toarray(), ref, rtol=0, atol=1e-12 * abs(ref).max())
    assert got.has_sorted_indices


def test_one_rank_level_equals_the_serial_formulas() -> None:
    """On one rank, ``coarsen`` gives ``P = T − (ω/ρ) D⁻¹ A T`` and ``Pᵀ A P`` (scipy's), with
    T the serial tentative prolongator of the same aggregates, and ρ within 2 % below
    the largest eigenvalue of ``D⁻¹ A``."""
    from scipy.sparse.linalg import eigsh

    comm = OneRank()
    rows, B = _rows()
    aggs, _ = petsc_mg.aggregations(comm, rows, 0.05, 10, 10)
    assert len(aggs) >= 2  # 210 blocks down to 10: two levels at least
    level = petsc_mg.coarsen(comm, rows, B, aggs[0])
    A = _bsr(rows)
    T, Bc = tentative_prolongator(aggs[0], B, False)
    d = 1.0 / A.diagonal()
    P_ref = T - (petsc_mg.OMEGA / level.rho) * (sp.diags(d) @ (A @ T))
    P = _bsr(level.P)
    assert abs(P - P_ref).max() <= 1e-14 * abs(P_ref).max()
    C_ref = (P_ref.T @ A @ P_ref).toarray()
    C = _bsr(level.coarse).toarray()
    assert abs(C - C_ref).max() <= 1e-13 * abs(C_ref).max()
    np.testing.assert_array_equal(level.B, Bc)
    G = sp.diags(np.sqrt(d))
    lam = eigsh(G @ A @ G, k=1, which="LA")[0][0]
    assert 0.98 * lam < level.rho <= lam * (1 + 1e-12)


def _elongated() -> tuple[petsc_mg.Rows, np.ndarray]:
    """10:1 flat blocks (the benchmark's "elongated" scene): 2/3 of the connections weak."""
    h = (1.0, 1.0, 0.1)
    system = ffdem.box_grid((7, 6, 5), h)
    E = 1e9
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(E, 0.0, 1.0))
    model.set_law(np.abs(system.contacts.normals[:, 2]) > 0.5,
                  ffdem.Elastic.from_continuum(E, 0.0, h[2]))  # fmt: skip
    n = system.n_blocks
    ip, ij, iv = block_rows(system, elastic_springs(model), np.arange(n), 0, n, n)
    return petsc_mg.Rows(ip, ij.astype(np.int64), iv, np.array([0, n]), n), near_nullspace(
        system, np.arange(n)
    )


def test_filtered_level_equals_the_serial_filtered_prolongator(monkeypatch) -> None:
    """On an anisotropic lattice the smoothing is filtered to the strong graph with
    ``U B_c = 0``, as the serial AMG's ``filter_entries`` (pyamg's reference path of
    ``smoothed_prolongator``, given the same ρ); the weak fraction is the serial one."""
    from ffdem.solvers import amg_setup

    comm = OneRank()
    rows, B = _elongated()
    weak = petsc_mg.weak_fraction(comm, rows, petsc_mg.THETA)
    assert weak >= 1.0 / 3.0
    aggs, strong = petsc_mg.aggregations(comm, rows, petsc_mg.ANISOTROPIC_THETA, 10, 10)
    level = petsc_mg.coarsen(comm, rows, B, aggs[0], strong=strong[0])
    A = _bsr(rows)
    A.sort_indices()
    T, Bc = tentative_prolongator(aggs[0], B, False)
    monkeypatch.setattr(amg_setup, "spectral_radius", lambda *a, **k: level.rho)
    P_ref = amg_setup.smoothed_prolongator(A, T, strong[0], Bc, petsc_mg.OMEGA, True,
                                           "diagonal", False)  # fmt: skip
    P = _bsr(level.P)
    assert abs(P - P_ref).max() <= 1e-13 * abs(P_ref).max()
    assert np.abs(P @ Bc - B).max() <= 1e-9 * np.abs(B).max()  # the modes are interpolated


def test_aggregations_stop_at_the_coarsest_size() -> None:
    """A model within ``max_coarse`` block rows has no levels (the coarse LU alone); the
    levels stop at the first one within it."""
    comm = OneRank()
    rows, _ = _rows()
    assert petsc_mg.aggregations(comm, rows, 0.05, 500, 10) == ([], [])
    aggs, strong = petsc_mg.aggregations(comm, rows, 0.05, 50, 10)
    sizes = [a.shape[1] for a in aggs]
    assert sizes and sizes[-1] <= 50 and all(s > 50 for s in sizes[:-1])
    assert [g.shape[0] for g in strong] == [rows.n_rows(), *sizes[:-1]]
    assert len(petsc_mg.aggregations(comm, rows, 0.05, 10, 2)[0]) == 1  # max_levels counts the fine


def test_bad_parameters_are_refused() -> None:
    petsc = pytest.importorskip("petsc4py.PETSc")
    with pytest.raises(InputError, match="ffdem_sa_max_coarse must be an integer"):
        petsc_mg.parameters(petsc, {"ffdem_sa_max_coarse": "many"})
    with pytest.raises(InputError, match="ffdem_sa_omega"):
        petsc_mg.parameters(petsc, {"ffdem_sa_omega": "2.5"})
    got = petsc_mg.parameters(petsc, {"ffdem_sa_theta": "0.1"})
    # max_coarse None: build_hierarchy's default (500, or 2000 on an anisotropic lattice)
    assert got == {"theta": 0.1, "omega": petsc_mg.OMEGA, "max_coarse": None, "max_levels": 10}


# ------------------------------------------------- through ffdem.solve, one rank


def _scene(system: ffdem.BlockSystem) -> ffdem.Model:
    m = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    z = system.centroids[:, 2]
    m.fix(z < 0.5)
    m.prescribe(z > z.max() - 0.1, (1e-4, 0.0, -2e-4))
    m.add_gravity(2500.0)
    return m


@pytest.mark.parametrize("distributed", [True, False])
def test_single_rank_sa_matches_direct(petsc: None, distributed: bool) -> None:
    """``petsc_solver="sa"`` on a distributed piece of one rank and on a replicated model
    gives the direct solve's answer to the solver tolerance, through three levels."""
    from ffdem.parallel import distributed_box_grid

    shape, spacing = (8, 7, 6), (1.0, 1.2, 0.9)
    system = distributed_box_grid(shape, spacing) if distributed else ffdem.box_grid(shape, spacing)
    got = ffdem.solve(_scene(system), method="petsc", petsc_solver="sa", tol=1e-10,
                      petsc_options="-ffdem_sa_max_coarse 10")  # fmt: skip
    ref = ffdem.solve(_scene(ffdem.box_grid(shape, spacing)), method="direct", tol=1e-10)
    assert got.info["pc_type"] == "mg" and len(got.info["hierarchy"]["block_rows"]) >= 3
    assert got.iterations <= 20
    np.testing.assert_allclose(got.dofs, ref.dofs, rtol=0, atol=1e-8 * abs(ref.dofs).max())


def test_sa_refuses_deformable_blocks_and_newton_tangents(petsc: None) -> None:
    """ffdem's levels take 6 × 6 blocks and elastic solves: a deformable model and a
    Newton tangent solver are refused by name, not solved with something else."""
    from ffdem.solvers.petsc import PetscSolver

    system = ffdem.box_grid((3, 3, 3), 1.0)
    m = _scene(system)
    m.set_deformable(system.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    with pytest.raises(InputError, match="rigid blocks only"):
        ffdem.solve(m, method="petsc", petsc_solver="sa")
    with pytest.raises(InputError, match="is for elastic solves"):
        PetscSolver(system, solver="sa")


@pytest.mark.parametrize("solver", ["gamg", "sa"])
@pytest.mark.parametrize("distributed", [True, False])
def test_petsc_solve_judged_against_its_floor(petsc: None, solver: str, distributed: bool) -> None:
    """The 200-block chain at tol = 1e-14, below its residual floor ε‖|K||u|‖/‖F‖ ≈ 1e-12
    (tests/solvers/test_solve_accuracy.py): the PETSc paths restart CG, then accept the answer
    within FLOOR_FACTOR × the floor (they refused it before, as they refused the layered
    benchmark scene at 1e-8), and it meets the closed form; one iteration is still
    refused, by name."""
    from ffdem.parallel import distributed_box_grid
    from ffdem.solvers.accuracy import FLOOR_FACTOR

    n = 200
    system = distributed_box_grid((1, 1, n), 1.0) if distributed else ffdem.box_grid((1, 1, n), 1.0)
    m = ffdem.Model(system, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([n - 1], (0.0, 0.0, -1e4))
    opts = "-ffdem_sa_max_coarse 10" if solver == "sa" else None
    r = ffdem.solve(m, method="petsc", petsc_solver=solver, tol=1e-14, petsc_options=opts)
    floor = r.info["residual_floor"]
    assert floor > 1e-14 and r.info["residual"] <= FLOOR_FACTOR * floor
    expected = -1e4 * np.arange(n) / 1e9
    assert np.allclose(r.displacement[:, 2], expected, rtol=1e-9, atol=0)
    with pytest.raises(ffdem.SolverError, match="did not converge"):
        ffdem.solve(m, method="petsc", petsc_solver=solver, tol=1e-14, petsc_options=opts,
                    maxiter=1)  # fmt: skip


def test_bench_petsc_sa_runs_every_scene(petsc: None, tmp_path) -> None:
    """The benchmark behind docs/petsc.md's scene table runs at a coarse size on two ranks:
    both solvers on all four scenes; ffdem's levels solve every one, and where GAMG
    solves too the answers agree to the solver tolerance (GAMG's Chebyshev smoother
    failed on a 600-block scene: DIVERGED_INDEFINITE_PC, recorded, not raised)."""
    import json

    from ffdem.benchmarks import bench_petsc_sa
    from ffdem.benchmarks.scenes import SCENES

    assert bench_petsc_sa.main(["--blocks", "600", "--ranks", "2", "--dir", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "bench_petsc_sa_600_2.json").read_text())
    assert [(r["scene"], r["solver"]) for r in rows] == [
        (s, k) for s in SCENES for k in bench_petsc_sa.SOLVERS
    ]
    for r in rows:
        assert r["ranks"] == 2
        if r["solver"] == "sa":
            assert "error" not in r and r["iterations"] >= 1 and r["residual"] <= 1e-7
            assert r.get("difference", 0.0) < 1e-6


def test_auto_is_sa_for_rigid_elastic_solves_and_gamg_otherwise() -> None:
    """``petsc_solver="auto"`` (the default): ffdem's levels where they apply, GAMG for
    deformable blocks and Newton tangents; a named solver is kept."""
    from ffdem.solvers.petsc_options import resolve_solver
    from ffdem.solvers.registry import PetscOptions

    assert PetscOptions().solver == "auto"
    assert resolve_solver("auto", rigid_elastic=True) == "sa"
    assert resolve_solver("auto", rigid_elastic=False) == "gamg"
    for name in ("gamg", "mumps", "sa"):
        assert resolve_solver(name, rigid_elastic=False) == name

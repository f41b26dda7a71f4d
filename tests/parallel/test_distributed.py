"""The distributed model: pieces of a box grid, their rows of K, and the 2-rank solve.

Without MPI: every rank's piece (built here for a given ``rank`` and ``size``)
must own its brick exactly once, hold one halo layer and nothing more, number
its blocks contiguously by rank, and give the rows of the serial K (the gold
reference) for its blocks. Under ``mpiexec -n 2`` (tests/mpi/distributed_scenes.py):
the distributed solve must equal the serial direct solve, each rank must hold
about N / P blocks, and the ``.pvtu`` must read back with VTK. The MPI part is
skipped without petsc4py/mpiexec, except with ``FFDEM_REQUIRE_PETSC=1`` (CI).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from polyhedra_helpers import boxes, wall_bounds

import ffdem
from ffdem.analyses.common import elastic_springs
from ffdem.parallel import distribute_system, distributed_box_grid
from ffdem.parallel.distributed import GridPartition, rank_grid
from ffdem.parallel.rows import block_rows, lean_block_rows, touching_block_rows

ROOT = Path(__file__).resolve().parents[2]
LAW = ffdem.Elastic.from_continuum(3e9, 0.3, 1.0)
SHAPE, SPACING = (5, 4, 7), (1.0, 1.2, 0.9)

#: Both sides direct (MUMPS against SuperLU): only rounding separates them.
DIRECT_AGREEMENT = 1e-10
#: GAMG solved to a relative residual of 1e-10: the error is bounded by κ · 1e-10
#: (κ of these small scenes is < 1e3), as in tests/solvers/test_petsc.py.
ITERATIVE_AGREEMENT = 1e-7


# ---------------------------------------------------------------- pieces, no MPI


@pytest.mark.parametrize("size", [1, 2, 3, 4, 6])
def test_pieces_own_each_block_once_with_one_halo_layer(size: int) -> None:
    """Owned bricks tile the grid; the halo is exactly the blocks within one layer."""
    serial = ffdem.box_grid(SHAPE, SPACING)
    n = serial.n_blocks
    pieces = [distributed_box_grid(SHAPE, SPACING, rank=r, size=size) for r in range(size)]
    owned = np.concatenate([p.serial_ids[p.owned] for p in pieces])
    assert np.array_equal(np.sort(owned), np.arange(n))
    numbers = np.empty(n, dtype=np.int64)
    ijk = np.stack(np.unravel_index(np.arange(n), SHAPE[::-1])[::-1], axis=1)  # (i, j, k)
    for p in pieces:
        lo, hi = p.owned_range
        assert np.array_equal(np.sort(p.global_ids[p.owned]), np.arange(lo, hi))
        numbers[p.serial_ids] = p.global_ids  # halo numbers must agree with their owners'
        # Same centroids as the serial grid, block for block.
        np.testing.assert_allclose(p.centroids, serial.centroids[p.serial_ids], atol=1e-12)
        # Halo = blocks within one index step (box distance 1) of an owned block.
        o = ijk[p.serial_ids[p.owned]]
        d = np.abs(ijk[:, None, :] - o[None, :, :]).max(axis=2).min(axis=1)
        assert np.array_equal(np.sort(p.serial_ids), np.flatnonzero(d <= 1))
        # Memory per rank: about N / P owned blocks (bricks differ by one layer at most).
        assert int(p.owned.sum()) <= -(-n // size) + n // min(SHAPE)
    own_of = np.concatenate([p.serial_ids[p.owned] for p in pieces])
    assert np.array_equal(np.sort(numbers[own_of]), np.arange(n))


def test_rank_grid_cuts_the_longest_axis() -> None:
    assert rank_grid((10, 10, 40), 2) == (1, 1, 2)
    assert rank_grid((10, 10, 40), 8) == (1, 2, 4) or rank_grid((10, 10, 40), 8) == (2, 1, 4)
    part = GridPartition.create((10, 10, 40), 8)
    assert part.size == 8 and part.offsets[-1] == 4000
    assert np.all(np.diff(part.offsets) == 500)


@pytest.mark.parametrize("size", [2, 6])
def test_piece_rows_equal_serial_K(size: int) -> None:
    """Each rank's block rows (from its piece alone) are the serial K's rows, renumbered."""
    serial = ffdem.box_grid(SHAPE, SPACING)
    n = serial.n_blocks
    ip, ix, v = block_rows(serial, elastic_springs(ffdem.Model(serial, LAW)), np.arange(n), 0, n, n)
    K = sp.bsr_matrix((v, ix, ip), shape=(6 * n, 6 * n)).toarray()
    pieces = [distributed_box_grid(SHAPE, SPACING, rank=r, size=size) for r in range(size)]
    numbers = np.empty(n, dtype=np.int64)
    for p in pieces:
        numbers[p.serial_ids] = p.global_ids
    dof = (np.argsort(numbers)[:, None] * 6 + np.arange(6)).ravel()
    K_new = K[np.ix_(dof, dof)]
    for p in pieces:
        lo, hi = p.owned_range
        D = elastic_springs(ffdem.Model(p, LAW))
        ip, ix, v = block_rows(p, D, p.global_ids, lo, hi, n)
        Kp = sp.bsr_matrix((v, ix, ip), shape=(6 * (hi - lo), 6 * n)).toarray()
        err = np.abs(Kp - K_new[6 * lo : 6 * hi]).max() / np.abs(K).max()
        assert err < 1e-14, (p.rank, err)
        # The lean rows (block_rows' route for a piece) against the touching contacts'
        # rows, the gold reference: the same structure, columns ascending, values to rounding.
        ip, ix, v = touching_block_rows(p, D, p.global_ids, lo, hi, n)
        lp, lx, lv = lean_block_rows(p, D, p.global_ids, lo, hi)
        np.testing.assert_array_equal(lp, ip)
        np.testing.assert_array_equal(lx, ix)
        np.testing.assert_allclose(lv, v, rtol=0, atol=1e-13 * np.abs(v).max())


def _geometry(name: str) -> ffdem.BlockSystem:
    if name == "arch":
        return ffdem.masonry.arch(24)
    if name == "wall":  # polyhedron cells and non-conforming (running-bond) contacts
        bounds, _ = wall_bounds(4, 4)
        return ffdem.from_polyhedra(*boxes(bounds))
    return ffdem.box_grid(SHAPE, SPACING)


@pytest.mark.parametrize("geometry", ["arch", "wall", "grid"])
@pytest.mark.parametrize("size", [2, 3])
def test_distribute_system_pieces(geometry: str, size: int) -> None:
    """A partitioned serial geometry: owned parts tile it, the halo is exactly the contact
    neighbours, and each rank's rows (from its piece alone) are the serial K's rows."""
    serial = _geometry(geometry)
    n = serial.n_blocks
    pairs = serial.contacts.pairs
    ip, ix, v = block_rows(serial, elastic_springs(ffdem.Model(serial, LAW)), np.arange(n), 0, n, n)
    K = sp.bsr_matrix((v, ix, ip), shape=(6 * n, 6 * n)).toarray()
    pieces = [distribute_system(serial, rank=r, size=size) for r in range(size)]
    owned = np.concatenate([p.serial_ids[p.owned] for p in pieces])
    assert np.array_equal(np.sort(owned), np.arange(n))
    numbers = np.empty(n, dtype=np.int64)
    for p in pieces:
        numbers[p.serial_ids] = p.global_ids
    dof = (np.argsort(numbers)[:, None] * 6 + np.arange(6)).ravel()
    K_new = K[np.ix_(dof, dof)]
    for p in pieces:
        mine = np.zeros(n, dtype=bool)
        mine[p.serial_ids[p.owned]] = True
        touch = mine[pairs[:, 0]] | mine[pairs[:, 1]]
        expect = np.union1d(np.flatnonzero(mine), pairs[touch].ravel())
        assert np.array_equal(p.serial_ids, expect)  # owned + their neighbours, nothing else
        np.testing.assert_array_equal(p.centroids, serial.centroids[p.serial_ids])
        # Only the vertices the local cells use are kept.
        assert len(p.mesh_points) < len(serial.mesh_points)
        lo, hi = p.owned_range
        ip, ix, v = block_rows(p, elastic_springs(ffdem.Model(p, LAW)), p.global_ids, lo, hi, n)
        Kp = sp.bsr_matrix((v, ix, ip), shape=(6 * (hi - lo), 6 * n)).toarray()
        assert np.abs(Kp - K_new[6 * lo : 6 * hi]).max() <= 1e-14 * np.abs(K).max()
        # Lean rows (polyhedra, non-conforming contacts) against the gold block_rows.
        Dp = elastic_springs(ffdem.Model(p, LAW))
        ip, ix, v = touching_block_rows(p, Dp, p.global_ids, lo, hi, n)
        lp, lx, lv = lean_block_rows(p, Dp, p.global_ids, lo, hi)
        np.testing.assert_array_equal(lx, ix)
        np.testing.assert_allclose(lv, v, rtol=0, atol=1e-13 * np.abs(v).max())
        for name, arr in serial.cell_sets.items():
            assert np.array_equal(
                p.serial_ids[p.cell_sets[name]], np.intersect1d(arr, p.serial_ids)
            )


def test_pvtu_of_a_polyhedron_piece(tmp_path: Path) -> None:
    """A 1-rank piece of a polyhedron wall writes a .pvtu that VTK reads back whole."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    serial = _geometry("wall")
    piece = distribute_system(serial, rank=0, size=1)
    model = ffdem.Model(piece, LAW)
    path = ffdem.write_pvtu(tmp_path / "wall", model)
    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    assert grid.GetNumberOfCells() == serial.n_blocks
    ids = vtk_to_numpy(grid.GetCellData().GetArray("block_id"))
    assert np.array_equal(np.sort(ids), np.arange(serial.n_blocks))
    vol = vtk_to_numpy(grid.GetCellData().GetArray("volume"))
    np.testing.assert_allclose(vol, serial.volumes[ids])


def test_distributed_input_errors(tmp_path: Path) -> None:
    with pytest.raises(ffdem.InputError, match="rank"):
        distributed_box_grid(SHAPE, SPACING, rank=2, size=2)
    with pytest.raises(ffdem.InputError, match="cannot be cut"):
        distributed_box_grid((1, 1, 2), 1.0, rank=0, size=3)
    with pytest.raises(ffdem.InputError, match="shape"):
        distributed_box_grid((2, 2), 1.0, rank=0, size=1)
    with pytest.raises(ffdem.InputError, match="cannot be cut"):
        distribute_system(ffdem.box_grid((2, 1, 1), 1.0), rank=0, size=3)
    with pytest.raises(ffdem.InputError, match="BlockSystem"):
        distribute_system("mesh.vtu", rank=0, size=2)
    piece = distributed_box_grid(SHAPE, SPACING, rank=0, size=2)
    model = ffdem.Model(piece, LAW)
    model.fix(piece.centroids[:, 2] < 0.5)
    # A serial method would solve rank 0's piece alone: refused, by name.
    for method in ("direct", "amg"):
        with pytest.raises(ffdem.InputError, match="method='petsc'"):
            ffdem.solve(model, method=method)
    # The explicit solve is distributed itself: refused here because this process is
    # one rank (or, without petsc4py, because it cannot exchange the halo).
    with pytest.raises(ffdem.InputError, match="cut for"):
        ffdem.solve(model, method="explicit")
    with pytest.raises(ffdem.InputError, match="write_pvtu"):
        ffdem.write_vtu(tmp_path / "x", model)
    with pytest.raises(ffdem.InputError, match="cut for 2 ranks"):
        ffdem.write_pvtu(tmp_path / "x", model)  # this process is one rank


def test_deformable_piece_is_refused_and_contact_data_is_sliced() -> None:
    # Why: the deformable route comes before the distributed one in solve(); a piece cut
    # for two ranks must not be solved alone by it. Per-contact data (joint-set tags of
    # cut_blocks, bed-joint flags of masonry.wall) must follow the piece's contacts.
    piece = distributed_box_grid(SHAPE, SPACING, rank=0, size=2)
    model = ffdem.Model(piece, ffdem.Elastic.from_continuum(1e9, 0.25, 1.0))
    model.fix(piece.centroids[:, 2] < 0.5)
    model.set_deformable()
    with pytest.raises(ffdem.InputError, match="distributed"):
        ffdem.solve(model, method="direct")
    wall = ffdem.masonry.wall(4, 4, (0.4, 0.2, 0.1))
    part = distribute_system(wall, rank=1, size=2)
    bed = np.asarray(part.contact_data["bed_joint"])
    assert bed.shape == (part.contacts.n_contacts,)
    # A bed joint is horizontal: its normal is vertical.
    assert np.array_equal(bed.astype(bool), np.abs(part.contacts.normals[:, 2]) > 0.5)


def test_one_rank_piece_is_the_serial_grid() -> None:
    """On one rank the piece is the whole grid, and any serial method solves it."""
    piece = distributed_box_grid(SHAPE, SPACING)
    serial = ffdem.box_grid(SHAPE, SPACING)
    assert piece.n_blocks == serial.n_blocks and piece.owned.all()
    assert np.array_equal(piece.serial_ids, np.arange(serial.n_blocks))
    assert piece.global_length_scale == pytest.approx(serial.length_scale, rel=1e-14)
    for name, arr in serial.cell_sets.items():
        assert np.array_equal(piece.cell_sets[name], arr), name


# ---------------------------------------------------------------- PETSc, one rank


def test_single_rank_distributed_matches_direct(petsc: None, tmp_path: Path) -> None:
    piece = distributed_box_grid(SHAPE, SPACING)
    serial = ffdem.box_grid(SHAPE, SPACING)
    res = []
    for system, method in ((piece, "petsc"), (serial, "direct")):
        m = ffdem.Model(system, LAW)
        z = system.centroids[:, 2]
        m.fix(z < 0.5)
        m.prescribe(z > z.max() - 0.1, (1e-4, 0.0, -2e-4))
        m.add_gravity(2500.0)
        opts = {"petsc_solver": "mumps"} if method == "petsc" else {}
        res.append(ffdem.solve(m, method=method, tol=1e-10, **opts))
    got, ref = res
    assert got.info["distributed"] and got.info["ranks"] == 1
    np.testing.assert_allclose(
        got.dofs, ref.dofs, rtol=0, atol=DIRECT_AGREEMENT * abs(ref.dofs).max()
    )
    np.testing.assert_allclose(
        got.stress, ref.stress, rtol=0, atol=DIRECT_AGREEMENT * abs(ref.stress).max()
    )
    path = ffdem.write_pvtu(tmp_path / "one", m, ref)  # a replicated model: one piece
    assert path.name == "one.pvtu" and (tmp_path / "one_0.vtu").exists()


def test_single_rank_refuses_a_piece_cut_for_two(petsc: None) -> None:
    piece = distributed_box_grid(SHAPE, SPACING, rank=0, size=2)
    model = ffdem.Model(piece, LAW)
    model.fix(piece.centroids[:, 2] < 0.5)
    with pytest.raises(ffdem.InputError, match="cut for rank 0 of 2"):
        ffdem.solve(model, method="petsc")


def test_mechanism_refused(petsc: None) -> None:
    """Supports that leave a rigid mode free (one roller) are a MechanismError."""
    piece = distributed_box_grid(SHAPE, SPACING)
    model = ffdem.Model(piece, LAW)
    model.fix(np.arange(1), dofs=["uz"])
    model.add_gravity(2500.0)
    with pytest.raises(ffdem.MechanismError, match="too few supports"):
        ffdem.solve(model, method="petsc")


# ---------------------------------------------------------------- MPI (2 ranks)


@pytest.fixture(scope="module")
def mpi_report(petsc: None, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("dist")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    script = ROOT / "tests" / "mpi" / "distributed_scenes.py"
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", "2", "-x", "PYTHONPATH",
           sys.executable, str(script), str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    return {r: json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)}


RUNS = [
    f"{scene}-{solver}"
    for scene in ("supported", "floating", "arch", "lower-half-fixed")
    for solver in ("mumps", "gamg", "sa")
] + ["supported-gamg-lean", "supported-sa-lu"]


@pytest.mark.parametrize("run", RUNS)
@pytest.mark.parametrize("r", [0, 1])
def test_mpi_distributed_matches_serial(mpi_report: dict, run: str, r: int) -> None:
    """Each rank's blocks (recovered_stress included) and contacts equal the serial direct
    solve's."""
    got = mpi_report[r][run]
    assert got["floating"] == run.startswith("floating")
    if run == "lower-half-fixed-sa":  # rank 0 holds fixed blocks only, and no aggregate
        assert len(got["levels"]) >= 2
        assert mpi_report[0][run]["owned_free"] == 0 < mpi_report[1][run]["owned_free"]
    assert got["residual"] <= 1e-10
    bound = DIRECT_AGREEMENT if "mumps" in run else ITERATIVE_AGREEMENT
    for key in ("dofs", "halo_dofs", "stress", "recovered", "reactions", "contacts"):
        assert got[key] <= bound, (key, got[key])
    assert got["halo_nan"]  # halo stresses (raw and recovered) are not claimed


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_sa_builds_its_levels(mpi_report: dict, r: int) -> None:
    """``petsc_solver="sa"`` really went through ffdem's levels (down to 10 block rows
    here), and a model within the coarsest size is solved by the coarse LU alone."""
    rep = mpi_report[r]
    assert rep["supported-sa"]["levels"][0] == 240 and len(rep["supported-sa"]["levels"]) >= 3
    assert rep["arch-sa"]["levels"][0] == 24 and len(rep["arch-sa"]["levels"]) >= 2
    assert rep["supported-sa-lu"]["levels"] == [240] and rep["supported-sa-lu"]["iterations"] == 1


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_sa_products_equal_the_serial_ones(mpi_report: dict, r: int) -> None:
    """The gold reference of the distributed set-up: on every level, the prolongator and
    the Galerkin operator that the two ranks built with halo exchanges equal scipy's
    ``T − (ω/ρ) D⁻¹ A T`` and ``Pᵀ A P`` of the gathered rows to rounding, and the
    Lanczos ρ (the same on both ranks) is within 2 % below the largest eigenvalue."""
    levels = mpi_report[r]["sa_products"]
    assert len(levels) >= 2
    for lev in levels:
        assert lev["P"] < 1e-13 and lev["C"] < 1e-13, lev
        assert lev["same_rho"] and 0.98 < lev["rho_over_lambda"] <= 1.0 + 1e-12, lev


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_each_rank_holds_half_plus_halo(mpi_report: dict, r: int) -> None:
    """Counts, not bytes: 6 × 5 × 8 on 2 ranks is cut along z into 6 × 5 × 4 bricks."""
    got = mpi_report[r]["supported-mumps"]
    assert got["n_global"] == 240 and got["owned"] == 120
    assert got["local_blocks"] == 120 + 30  # one 6 × 5 halo layer
    assert got["model_rows"] == got["local_blocks"]  # the Model's arrays are local too


def test_mpi_pvtu_reads_back(mpi_report: dict) -> None:
    pv = mpi_report[0]["pvtu"]
    assert pv["cells"] == 240 and pv["ids_sorted"] and pv["ranks"] == [0, 1]
    assert pv["disp_err"] == 0.0  # the pieces carry the solved values exactly
    assert mpi_report[0]["direct_refused"] and mpi_report[1]["direct_refused"]


@pytest.mark.parametrize("r", [0, 1])
def test_mpi_refusals_reach_every_rank(mpi_report: dict, r: int) -> None:
    """A non-finite load on rank 1's block and a mechanism fixed on rank 0's block are
    refused on both ranks (a refusal on one rank alone would hang the other)."""
    assert mpi_report[r]["nan_refused"] and mpi_report[r]["mechanism_refused"]


def test_bench_distributed_counts(petsc: None, tmp_path: Path) -> None:
    """The benchmark runs on 2 ranks and reports per-rank counts: the distributed
    model holds its half plus a halo layer, the replicated one every block."""
    from ffdem.benchmarks import bench_distributed as bd

    assert bd.main(["--n", "6", "--ranks", "2", "--dir", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "bench_distributed.json").read_text())
    got = {(r["mode"], r["rank"]): r for r in rows}
    for r in (0, 1):
        dist, rep = got["distributed", r], got["replicated", r]
        assert dist["owned"] == 108 and dist["local"] == 108 + 36  # 6 × 6 × 3 + a 6 × 6 layer
        assert rep["local"] == 216
        # Both converge (their iteration counts differ: bricks and PT-Scotch give
        # GAMG different aggregates).
        assert dist["residual"] <= 1e-8 and rep["residual"] <= 1e-8
        # Counted bytes scale with the local blocks: the piece holds 144/216 of the grid's.
        assert dist["model_bytes"] < 0.75 * rep["model_bytes"]
        assert dist["rss_end_gb"] > 0
        # The per-process floor (Python, NumPy, PETSc loaded) is below every stage's peak.
        assert 0 < dist["rss_floor_gb"] <= dist["rss_build_gb"] <= dist["rss_end_gb"]
    assert (tmp_path / "bench_distributed_6.json").exists()  # the per-size copy


def test_bench_distributed_ratios() -> None:
    """The P = 2 / P = 1 line takes the largest rank's peak and the wall times."""
    from ffdem.benchmarks import bench_distributed as bd

    row = {"mode": "distributed", "n_blocks": 1000, "ranks": 1, "rss_end_gb": 2.0}
    rows = [
        {**row, "total": 10.0, "wall": 20.0},
        {**row, "ranks": 2, "rank": 0, "rss_end_gb": 1.1, "total": 6.0, "wall": 12.0},
        {**row, "ranks": 2, "rank": 1, "rss_end_gb": 1.3, "total": 7.0, "wall": 12.0},
    ]
    (line,) = bd.ratios(rows)
    assert "peak RSS 0.65×" in line and "ffdem.solve 0.70×" in line and "wall 0.60×" in line
    # With a floor of 0.5 GB per process: (1.3 − 0.5) / (2.0 − 0.5) = 0.53 above it.
    (line,) = bd.ratios([{**r, "rss_floor_gb": 0.5} for r in rows])
    assert "peak RSS 0.65× raw, 0.53× above the per-process floor" in line


@pytest.mark.parametrize("build", ["grid", "rcb"])
@pytest.mark.parametrize("size", [1, 2, 3])
def test_pieces_know_their_serial_contacts_and_points(build: str, size: int) -> None:
    """Every local contact and point of a piece names its serial one (same pair, same
    point positions), and over the ranks ``counted_contacts`` takes each serial contact
    exactly once: what checkpoints and the per-rank output rely on."""
    serial = ffdem.box_grid((4, 3, 2), 0.5)
    sc = serial.contacts
    seen = np.zeros(sc.n_contacts, dtype=np.int64)
    for r in range(size):
        piece = (
            distributed_box_grid((4, 3, 2), 0.5, rank=r, size=size)
            if build == "grid"
            else distribute_system(serial, rank=r, size=size)
        )
        c = piece.contacts
        assert np.array_equal(piece.serial_ids[c.pairs], sc.pairs[piece.serial_contacts])
        assert np.allclose(c.qp_points, sc.qp_points[piece.serial_points], rtol=0, atol=1e-12)
        assert piece.n_serial_points == len(sc.qp_weights)
        np.add.at(seen, piece.serial_contacts[piece.counted_contacts], 1)
    assert np.all(seen == 1)

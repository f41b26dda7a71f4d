"""Newton on a distributed jointed slope against serial, and checkpoints across rank counts.

``mpiexec`` runs tests/mpi/newton_slope_scenes.py: first on 2 ranks (``write``:
the serial reference, a serial and a 2-rank checkpoint of the lateral ramp
stopped after step 4), then on 3 and on 1 rank (``resume``: both files resumed
on that partition, the 2-rank file also serially). Reason: the distributed
problem is the serial one cut into rows, and a checkpoint holds the converged
state in the serial numbering, so every run — uninterrupted, or resumed on any
partition from a file written on any other — converges to the states of the
uninterrupted serial solve to the solves' accuracy (tol 1e-11; MUMPS for the
distributed tangents). The point states are compared only where the serial
state is decided beyond a margin from its threshold (the script's
``robust_states``). Skipped without petsc4py/mpiexec, except with
``FFDEM_REQUIRE_PETSC=1``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "mpi" / "newton_slope_scenes.py"
STOP = 5  # as in the script: the checkpoint holds step STOP - 1


def _mpiexec(ranks: int, out: Path, mode: str) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), "-x",
           "PYTHONPATH", sys.executable, str(SCRIPT), str(out), mode]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec -n {ranks} {mode} failed:\n{proc.stdout}\n{proc.stderr}"


@pytest.fixture(scope="module")
def reports(petsc: None, tmp_path_factory: pytest.TempPathFactory) -> dict[int, list[Any]]:
    """The rank reports of the runs on 2 (write), 3 and 1 (resume) ranks, by rank count."""
    out = tmp_path_factory.mktemp("slope")
    _mpiexec(2, out, "write")
    _mpiexec(3, out, "resume")
    _mpiexec(1, out, "resume")
    got: dict[int, list[Any]] = {}
    for size, mode in ((2, "write"), (3, "resume"), (1, "resume")):
        got[size] = [json.loads((out / f"{mode}{size}_rank{r}.json").read_text())
                     for r in range(size)]  # fmt: skip
    got[0] = [out]  # the folder, for the files themselves
    return got


def _same_as_serial(rep: dict[str, Any], where: str, resumed: bool = False) -> None:
    for key in ("u", "rot", "tau", "plastic", "lam"):
        assert rep[key] <= 1e-8, (where, key, rep[key])
    assert rep["states_compared"] > 0 and rep["states_differ"] == 0, (where, rep)
    assert rep["failed"] == [True, True] and rep["collapse"] == [True, True], where
    assert rep["bracket"][0] == pytest.approx(rep["bracket"][1], rel=1e-8, abs=0.0), where
    assert rep["last_step"][0] == rep["last_step"][1], where
    # A resumed run takes up at the step after the checkpoint's, not from the start.
    assert rep["first_step"][0] == (STOP if resumed else 1), where


@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_distributed_slope_matches_serial(reports: dict[int, list[Any]], ranks: int) -> None:
    """Displacements, rotations, point tractions, plastic history, λ, the collapse flag and
    bracket, and the point states away from their thresholds equal the serial solve's on
    1, 2 and 3 ranks (the serial solve certifying along the step's own directions, as the
    distributed one does)."""
    for rep in reports[ranks]:
        assert rep["size"] == ranks
        _same_as_serial(rep["direct"], f"{ranks} ranks, rank {rep['rank']}")


def test_scene_slips_and_opens(reports: dict[int, list[Any]]) -> None:
    """The compared states include many sticking, slipping and open points (else the state
    comparison would test nothing)."""
    counts = reports[2][0]["counts"]
    assert min(counts.values()) >= 50, counts


@pytest.mark.parametrize("ranks", [1, 3])
def test_checkpoint_resumes_on_other_rank_counts(reports: dict[int, list[Any]], ranks: int) -> None:
    """A checkpoint written on 2 ranks, and one written serially, resumed on 1 and 3 ranks
    finish as the uninterrupted serial solve (to 1e-8), from the step after the file's; on
    rank 0 the 2-rank file resumed serially does too."""
    assert all(rep["stopped"] for rep in reports[2])  # the writing runs were interrupted
    for rep in reports[ranks]:
        for name in ("resume_dist2", "resume_serial"):
            _same_as_serial(rep[name], f"{name} on {ranks}, rank {rep['rank']}", resumed=True)
    _same_as_serial(reports[ranks][0]["serial_resume_dist2"], "serial resume", resumed=True)


def test_distributed_checkpoint_is_the_serial_file(reports: dict[int, list[Any]]) -> None:
    """The file written on 2 ranks has the serial file's keys, shapes, fingerprint and step
    (it is the serial format, in the serial numbering), and states close to it."""
    out = reports[0][0]
    with np.load(out / "dist2.npz") as a, np.load(out / "serial.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert a[k].shape == b[k].shape and a[k].dtype == b[k].dtype, k
            if k.startswith("fp_"):
                assert str(a[k]) == str(b[k]), k
        assert int(a["step"]) == int(b["step"]) == STOP - 1
        scale = np.max(np.abs(b["dofs"]))
        assert np.max(np.abs(a["dofs"] - b["dofs"])) <= 1e-8 * scale


@pytest.mark.parametrize("ranks", [1, 3])
def test_bad_checkpoints_are_refused_on_every_rank(
    reports: dict[int, list[Any]], ranks: int
) -> None:
    """A missing resume file, a checkpoint in a missing folder and the checkpoint of another
    model (other loads) raise the same InputError on every rank (none is left waiting)."""
    want = ["does not exist or is not a file", "does not exist", "its loads differ"]
    for rep in reports[ranks]:
        assert len(rep["refused"]) == 3
        for got, text in zip(rep["refused"], want, strict=True):
            assert text in got, (rep["rank"], got)
        assert rep["refused"] == reports[ranks][0]["refused"]


def _pieces(out: Path, stem: str, ranks: int) -> dict[str, np.ndarray]:
    """Point data of the pieces ``<stem>_<r>.vtu``, concatenated over the ranks."""
    import meshio

    meshes = [meshio.read(out / f"{stem}_{r}.vtu") for r in range(ranks)]
    return {k: np.concatenate([m.point_data[k] for m in meshes]) for k in meshes[0].point_data}


def test_pvtu_pieces_carry_point_states_and_tractions(reports: dict[int, list[Any]]) -> None:
    """The 2-rank result written by write_pvtu: the points pieces hold every serial contact
    point once, with the serial point's traction (to 1e-8 of the largest) and state (where
    it is away from its threshold); the contacts pieces every serial contact once; and VTK
    reads each .pvtu index as one grid."""
    import pickle

    import vtk

    out = reports[0][0]
    ref = pickle.loads((out / "reference.pkl").read_bytes())
    pts = _pieces(out, "slope2_points", 2)
    ids = pts["point_id"]
    q = len(ref["state"])
    assert np.array_equal(np.sort(ids), np.arange(q))
    tau = ref["tau"][ids]
    assert np.max(np.abs(pts["traction"] - tau)) <= 1e-8 * np.max(np.abs(ref["tau"]))
    robust = ref["robust"][ids]
    assert np.array_equal(pts["state"][robust], ref["state"][ids][robust])
    assert set(np.unique(pts["state"][robust])) == {0, 1, 2}
    contacts = _pieces(out, "slope2_contacts", 2)["contact_id"]
    assert len(np.unique(contacts)) == len(np.unique(ref["contacts"]))
    for name, count in (("slope2_points.pvtu", q), ("slope2.pvtu", ref["n_blocks"])):
        reader = vtk.vtkXMLPUnstructuredGridReader()
        reader.SetFileName(str(out / name))
        reader.Update()
        assert reader.GetOutput().GetNumberOfCells() == count, name
    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(out / "slope2_points.pvtu"))
    reader.Update()
    assert reader.GetOutput().GetPointData().GetArray("traction") is not None

"""Shared fixtures and helpers for the ffdem tests."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

import ffdem
from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern


def loaded_model(shape=(4, 3, 3), seed: int = 3) -> ffdem.Model:
    """A box grid clamped at its base under random block forces (elastic)."""
    s = ffdem.box_grid(shape, (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.fix(s.centroids[:, 2] < s.centroids[:, 2].min() + 1e-9)
    rng = np.random.default_rng(seed)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e4)
    return m


def global_K(model: ffdem.Model):
    """Full scalar CSR stiffness of a model (no constraints applied)."""
    system = model.system
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    pattern = stiffness_pattern(system)
    return pattern.to_csr(pattern.fill(contact_stiffness(system, D))), D


def hex_to_tets(points: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Split VTK hexahedra into 6 positively oriented tetrahedra each (conforming)."""
    # Kuhn (Freudenthal) split along the 0-6 diagonal; conforming on a structured grid.
    local = [(0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)]
    tets = np.concatenate([hexes[:, list(t)] for t in local])
    a, b, c, d = (points[tets[:, i]] for i in range(4))
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    flip = vol < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return tets


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def mixed_mesh():
    """A conforming 2×2×1 mesh of pyramids, wedges and a hexahedron.

    Hex (0,0) is split into 6 pyramids about an added centre point, hexes (1,0) and
    (1,1) into 2 wedges each and hex (0,1) is kept. The wedges split only faces
    normal to z, and nothing lies above or below them, so the mesh is conforming.
    (Tetrahedra would split side faces and are tested on their own.)
    """
    import meshio

    from ffdem import box_grid
    from ffdem.geometry.meshio_import import CELL_FACES

    g = box_grid((2, 2, 1), 1.0)
    pts = np.array(g.mesh_points)
    hexes = np.array(g.mesh_cells[0][1])
    centre = len(pts)
    pts = np.vstack([pts, pts[hexes[0]].mean(axis=0)])
    pyramids = np.array([list(reversed(f)) + [centre] for f in CELL_FACES["hexahedron"]])
    pyramids = np.array([hexes[0][list(p[:4])].tolist() + [centre] for p in pyramids])
    wedges = np.array(
        [h[w] for h in hexes[[1, 3]] for w in ([0, 1, 2, 4, 5, 6], [0, 2, 3, 4, 6, 7])]
    )
    cells = [("pyramid", pyramids), ("wedge", wedges), ("hexahedron", hexes[2:3])]
    return meshio.Mesh(pts, cells)


#: CI installs PETSc (make test runs make petsc) and sets this, so MPI tests fail there
#: instead of skipping when the back end is missing.
REQUIRE_PETSC = os.environ.get("FFDEM_REQUIRE_PETSC") == "1"


def petsc_missing() -> str | None:
    """Why the PETSc/MPI tests cannot run here, or None."""
    from ffdem.solvers.petsc import petsc_available

    if not petsc_available():
        return "petsc4py is not installed (run `make petsc`)"
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        return "mpi4py is not installed (run `make petsc`)"
    if shutil.which("mpiexec") is None:
        return "mpiexec is not on PATH (apt-get install libopenmpi-dev)"
    return None


@pytest.fixture(scope="module")
def petsc() -> None:
    """Skip (or, under FFDEM_REQUIRE_PETSC=1, fail) when PETSc or MPI is missing."""
    why = petsc_missing()
    if why is not None:
        if REQUIRE_PETSC:
            pytest.fail(f"FFDEM_REQUIRE_PETSC=1 but {why}")
        pytest.skip(why)

"""The scenes of the solver benchmarks: the seed case and three hard lattices.

``build_scene(scene, blocks)`` builds an elastic block lattice at about
``blocks`` blocks; :data:`SIZES` names the sizes of the scaling series. The
scenes are described in :mod:`ffdem.benchmarks.bench_solvers` and
docs/performance.md. :func:`linear_system` gives a scene's reduced system
``K_ff u = F`` as the AMG path builds it, for benchmarks and tests of the
linear solvers alone (and for the experiments in the repository's
``experiments/`` folder).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

import ffdem
from ffdem.validation.boussinesq import Case, build_model

log = logging.getLogger("ffdem.benchmarks.scenes")

SCENES = ("seed", "column", "layered", "elongated")

#: Size labels and their target block counts. "35^3" is the seed paper's size.
SIZES: dict[str, int] = {
    "1e3": 1_000,
    "1e4": 10_000,
    "35^3": 35**3,
    "1e5": 100_000,
    "4e5": 400_000,
    "1e6": 1_000_000,
}
DEFAULT_SIZES = ("1e3", "1e4", "35^3", "1e5")
LARGE_SIZES = ("4e5", "1e6")
#: Sizes run for each scene by default: the seed geometry gets the whole series,
#: the hard scenes a small and a medium size (plus 1e6 with --large).
SCENE_SIZES: dict[str, tuple[str, ...]] = {
    "seed": DEFAULT_SIZES,
    "column": ("1e3", "1e4", "1e5"),
    "layered": ("1e3", "1e4", "1e5"),
    "elongated": ("1e3", "1e4", "1e5"),
}
SCENE_LARGE: dict[str, tuple[str, ...]] = {
    "seed": LARGE_SIZES,
    "column": ("1e6",),
    "layered": ("1e6",),
    "elongated": ("1e6",),
}
AMG_TOLS = (1e-4, 1e-6, 1e-8)
#: Tolerance of the AMG reference where a direct factor is too large.
REF_AMG_TOL = 1e-12
#: Unbalanced-force ratio the explicit solver stops at (where it exists).
EXPLICIT_TOL = 1e-5
#: Largest scene the explicit solver is run on by default: its steps grow with
#: the number of blocks across the scene (cost ~ n^(4/3)); measured at 10³
#: blocks: 5 s for the seed scene (2,030 steps), 109 s for the column (81,820).
EXPLICIT_MAX_BLOCKS = 2_000

#: AMG iteration target of issue 4, at tol 1e-8.
TARGET_ITERATIONS = 15


# --------------------------------------------------------------------- scenes
def _nearest(target: float, candidates: Sequence[int], power: float) -> int:
    """The candidate c whose c**power is nearest to target on a log scale."""
    return min(candidates, key=lambda c: abs(math.log(c**power / target)))


def scene_shape(scene: str, blocks: int) -> tuple[int, int, int]:
    """Grid shape (nx, ny, nz) of ``scene`` with about ``blocks`` blocks."""
    if scene == "seed":
        if blocks == 35**3:
            return (35, 35, 35)
        odd = range(3, 2 * round(blocks ** (1 / 3)) + 3, 2)  # the load needs odd n
        n = _nearest(blocks, list(odd), 3)
        return (n, n, n)
    if scene == "column":
        k = max(2, round((blocks / 20) ** (1 / 3)))
        return (k, k, 20 * k)
    if scene == "layered":
        n = max(5, round(blocks ** (1 / 3)))
        return (n, n, n)
    if scene == "elongated":
        m = max(2, round((blocks / 10) ** (1 / 3)))
        return (m, m, 10 * m)
    raise ffdem.InputError(f"unknown scene {scene!r}; use one of {SCENES}")


def _top_pressure(model: ffdem.Model, pressure: float) -> None:
    """A downward pressure on the top faces over the central ninth of the plan."""
    s = model.system
    bnd = s.boundary
    lo, hi = s.centroids.min(axis=0), s.centroids.max(axis=0)
    span = hi - lo
    mid = (lo + hi) / 2
    top = bnd.normals[:, 2] > 0.5
    central = np.all(np.abs(bnd.centroids[:, :2] - mid[:2]) <= span[:2] / 6 + 1e-9, axis=1)
    faces = np.flatnonzero(top & central)
    if len(faces) == 0:  # tiny grids: the face nearest the centre
        faces = np.flatnonzero(top)
        faces = faces[[np.argmin(np.linalg.norm(bnd.centroids[faces, :2] - mid[:2], axis=1))]]
    model.add_traction(faces, np.array([0.0, 0.0, -pressure]))


def build_scene(scene: str, blocks: int) -> ffdem.Model:
    """The elastic model of ``scene`` (see the module docstring) at about ``blocks`` blocks."""
    shape = scene_shape(scene, blocks)
    # Elastic scenes: the face rule leaves K unchanged (to rounding), and interior
    # Gauss points (4 per face instead of the contacts' default 9) keep the
    # assembly cost and the matrices of the measured benchmark baselines.
    rule = "gauss"
    if scene == "seed":
        return build_model(Case(n=shape[0], nu=0.3))
    if scene == "column":
        s = ffdem.box_grid(shape, 1.0, face_rule=rule)
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e10, 0.25, 1.0))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0, g=(0.981, 0.0, -9.81))
        return m
    if scene == "layered":
        s = ffdem.box_grid(shape, 1.0, face_rule=rule)
        stiff = ffdem.Elastic.from_continuum(5e10, 0.25, 1.0)
        soft = ffdem.Elastic.from_continuum(5e4, 0.25, 1.0)
        m = ffdem.Model(s, stiff)
        layer = np.floor(5 * s.centroids[:, 2] / shape[2]).astype(int)
        soft_block = layer % 2 == 1
        m.set_law(np.any(soft_block[s.contacts.pairs], axis=1), soft)
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0)
        _top_pressure(m, 1e6)
        return m
    if scene == "elongated":
        h = (1.0, 1.0, 0.1)
        s = ffdem.box_grid(shape, h, face_rule=rule)
        E = 1e9
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, 0.0, 1.0))
        vertical = np.abs(s.contacts.normals[:, 2]) > 0.5
        m.set_law(vertical, ffdem.Elastic.from_continuum(E, 0.0, h[2]))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0)
        _top_pressure(m, 1e6)
        return m
    raise ffdem.InputError(f"unknown scene {scene!r}; use one of {SCENES}")


def linear_system(model: ffdem.Model) -> tuple[sp.bsr_matrix, np.ndarray, np.ndarray]:
    """``(K_ff, B, F)`` exactly as ``ffdem.solve(method="amg")`` builds them.

    Moved here from the ``tune_amg`` experiment (now ``experiments/tune_amg.py``):
    the tests of the AMG set-up, the V-cycle and the Krylov solvers use it.
    """
    from ffdem.analyses.common import prepare
    from ffdem.analyses.linear import block_near_nullspace
    from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern

    setup = prepare(model)
    system = model.system
    pattern = stiffness_pattern(system)
    red = pattern.reduced_blocks(setup.free_mask)
    kn, ks = model.spring_stiffness()
    K = pattern.fill(contact_stiffness(system, face_frame_D(system.contacts.normals, kn, ks)))
    A = red.matrix(K)
    q = setup.prescribed.ravel()
    rows = red.dofs
    b = setup.loads.ravel()[rows] - (K @ q)[rows]
    b[~red.keep.ravel()] = 0.0
    return A, block_near_nullspace(setup, red), b


# ---------------------------------------------------------------------- cases

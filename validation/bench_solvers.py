"""Solver benchmark suite: direct, AMG (and explicit, where it exists) on hard scenes.

Scenes
------
Every scene is an elastic block lattice of boxes from :func:`ffdem.box_grid`;
``build_scene(scene, blocks)`` makes it at about ``blocks`` blocks.

``seed``
    The seed paper's case (``validation.boussinesq``, ν = 0.3): a cube of n³
    cubic blocks (n odd), a point load on the centre of the free top face and
    Boussinesq tractions on the other five faces. It has no supports, so it is
    *floating*: six rigid-body modes, self-equilibrated loads. At 35³ blocks
    it is the paper's scene; the other sizes form the scaling series (10³,
    10⁴, 10⁵, 4·10⁵, 10⁶ blocks).
``column``
    A slender column of k × k × 20k unit cubes (E = 10 GPa, ν = 0.25), fixed
    at its base, under its weight (ρ = 2500 kg/m³) plus a pseudo-static
    horizontal acceleration of 0.1 g, so that it bends as well as shortens.
    Slender, bending-dominated structures are the classical hard case for
    iterative and explicit solvers (DESIGN §7).
``layered``
    A cube of n³ unit cubes in five horizontal layers of equal thickness whose
    joints alternate stiff (E = 50 GPa) and soft (E = 50 kPa, 10⁶ times softer);
    a contact touching a soft layer is soft. Fixed base, self-weight and a
    1 MPa pressure on the central ninth of the top. The stiffness contrast
    tests whether the aggregates and the rigid-mode near-nullspace still
    represent the smooth error.
``elongated``
    A cube of m × m × 10m flat blocks of 1 × 1 × 0.1 m (10:1), springs
    calibrated per face to one isotropic continuum (E = 1 GPa, ν = 0): a face
    normal to z gets ``kn = E / 0.1``, the others ``kn = E / 1``, so the
    operator couples vertical neighbours 100 times more strongly than
    horizontal ones. Fixed base, self-weight and the 1 MPa central pressure.

Every load is linear elastic; the displacement magnitude does not matter, only
the solvers' agreement with a tight reference.

Measurements
------------
Each case (scene, size, method) runs in a fresh child process
(``python -m validation.bench_solvers --case ...``) so that its peak RSS
(``getrusage(RUSAGE_SELF).ru_maxrss``) is its own. In the child, the case is
solved ``--repeat`` times, each on a freshly built model (the sparsity
pattern, the factor analysis and the AMG aggregates are really built every
time); timings are the medians of those repeats. ``assembly`` is the pattern
build plus the stiffness assembly, ``solve`` is factorisation or AMG setup
plus the solve itself (what ``Result.timings`` calls ``factor`` and
``solve``), and ``total`` is ``ffdem.solve`` end to end (post-processing
included). The error is ``‖u − u_ref‖ / ‖u_ref‖`` over the block
displacements, where ``u_ref`` is a direct (CHOLMOD) solve up to
``--direct-max-blocks`` blocks and an AMG solve at ``tol = 1e-12`` above.
The BLAS libraries and their thread counts are read in each child with
threadpoolctl.

Run ``python -m validation.bench_solvers`` (``make bench-solvers``); add
``--large`` for 4·10⁵ and 10⁶ blocks. Results go to ``out/bench``: one JSON per
case under ``cases/`` (a case whose JSON exists is skipped unless ``--force``,
so an interrupted run resumes), ``bench_solvers.json``, ``bench_solvers.md``
and the figures ``scaling.png`` and ``seed_speed_error.png``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from validation.boussinesq import Case, build_model

log = logging.getLogger("validation.bench_solvers")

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
#: Largest scene the explicit solver is run on (its cost grows as n^(4/3)).
EXPLICIT_MAX_BLOCKS = 20_000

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
    model.add_traction(faces, (0.0, 0.0, -pressure))


def build_scene(scene: str, blocks: int) -> ffdem.Model:
    """The elastic model of ``scene`` (see the module docstring) at about ``blocks`` blocks."""
    shape = scene_shape(scene, blocks)
    if scene == "seed":
        return build_model(Case(n=shape[0], nu=0.3))
    if scene == "column":
        s = ffdem.box_grid(shape, 1.0)
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e10, 0.25, 1.0))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0, g=(0.981, 0.0, -9.81))
        return m
    if scene == "layered":
        s = ffdem.box_grid(shape, 1.0)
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
        s = ffdem.box_grid(shape, h)
        E = 1e9
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, 0.0, 1.0))
        vertical = np.abs(s.contacts.normals[:, 2]) > 0.5
        m.set_law(vertical, ffdem.Elastic.from_continuum(E, 0.0, h[2]))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0)
        _top_pressure(m, 1e6)
        return m
    raise ffdem.InputError(f"unknown scene {scene!r}; use one of {SCENES}")

"""ffdem's own distributed smoothed-aggregation hierarchy, handed to PETSc's PCMG.

``petsc_solver="sa"``, the default (``"auto"``) of ``method="petsc"`` for the
elastic solve of rigid blocks, replicated or distributed (docs/petsc.md,
"ffdem's own distributed hierarchy"). Every rank holds only its block rows of
each level (owned rows, global block columns: :mod:`ffdem.solvers.sa_rows`);
the set-up (:mod:`ffdem.solvers.sa_levels`) runs ffdem's serial block kernels
(:mod:`ffdem.solvers.amg_setup`) on them and exchanges only the rows of the
halo, once per product:

1. **Aggregation** of the owned nodes by the contact-stiffness graph of the
   owned rows and columns (:func:`~ffdem.solvers.amg_setup.stiffness_aggregates`
   on that graph, every level at once). Aggregates never cross a rank
   boundary, as in GAMG; an isolated node (a fully fixed block, whose
   couplings are zeroed) is not aggregated.
2. **Tentative prolongator** ``T`` and the coarse rigid modes, per rank
   (:func:`~ffdem.solvers.amg_setup.tentative_prolongator`).
3. **Smoothing** ``P = T − (ω/ρ) D⁻¹ A T`` with ``ρ(D⁻¹ A)`` from a Lanczos
   run on the distributed operator; ``A T`` needs the rows of ``T`` of the
   halo blocks (one exchange).
4. **Galerkin product** ``A_c = Σ_r P_rᵀ (A P)_r`` over the owned rows r:
   ``A P`` needs the rows of ``P`` of the halo (one exchange); each rank forms
   its share ``P_rᵀ (A P)_r`` locally and sends the coarse rows that other
   ranks own to them, where they are summed.

Nothing of the whole model is held by any rank, and no product holds more
than the rank's own rows plus one halo layer: PETSc 3.18's parallel
``MatPtAP``, which GAMG calls, holds explicit transposes and its local
``A P`` at once and took 12 kB per owned block on two ranks
(docs/scaling.md). The coarsest level is solved by a redundant LU on every
rank. The levels go to PCMG as BAIJ matrices (block size 6) with their
interpolations; CG, the Chebyshev/Jacobi smoothers and the coarse solve are
PETSc's.

This module hands the levels to PETSc (:func:`build_hierarchy`,
:func:`configure_pc`); it imports neither PETSc nor MPI itself, so the serial
install imports it with the analyses that call it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry.faces import FloatArray, IntArray
from .amg import FILTER_WEAK_FRACTION
from .petsc_matrix import create_baij
from .sa_levels import (
    ANISOTROPIC_MAX_COARSE,
    ANISOTROPIC_THETA,
    MAX_COARSE,
    MAX_LEVELS,
    OMEGA,
    THETA,
    aggregations,
    coarsen,
    weak_fraction,
)
from .sa_rows import Rows, local_galerkin

__all__ = [
    "ANISOTROPIC_MAX_COARSE", "ANISOTROPIC_THETA", "MAX_COARSE", "MAX_LEVELS", "OMEGA",
    "PARAMETERS", "RIGID_ONLY", "THETA", "Hierarchy", "Rows", "aggregations",
    "build_hierarchy", "coarsen", "configure_pc", "hierarchy_for", "local_galerkin",
    "parameters", "weak_fraction",
]  # fmt: skip

log = logging.getLogger(__name__)

#: Why a model with deformable blocks (12 × 12 block rows) is refused.
RIGID_ONLY = (
    "petsc_solver='sa' takes rigid blocks only (6 DOFs); a model with deformable "
    "blocks is solved with petsc_solver='gamg'"
)

#: The set-up's parameters as options of PETSc's database (command line,
#: ``PETSC_OPTIONS`` or the solve's ``petsc_options``), with their defaults.
#: (None: the default of :func:`build_hierarchy`, which depends on the anisotropy.)
PARAMETERS: dict[str, tuple[type, float | None]] = {
    "ffdem_sa_theta": (float, None),
    "ffdem_sa_omega": (float, OMEGA),
    "ffdem_sa_max_coarse": (int, None),
    "ffdem_sa_max_levels": (int, MAX_LEVELS),
}


def parameters(PETSc: Any, given: dict[str, str]) -> dict[str, Any]:
    """``theta``, ``omega``, ``max_coarse``, ``max_levels`` from PETSc's options and ``given``.

    Raises
    ------
    InputError
        A value that is not a number of the option's type, or out of range.
    """
    from .petsc_options import options_scope

    out: dict[str, Any] = {}
    with options_scope(PETSc, {}, given):
        db = PETSc.Options()
        for name, (kind, default) in PARAMETERS.items():
            text = db.getString(name) if db.hasName(name) else None
            try:
                value = default if text is None else kind(text)
            except ValueError:
                what = "an integer" if kind is int else "a number"
                raise InputError(f"PETSc option -{name} must be {what}, got {text!r}") from None
            out[name.removeprefix("ffdem_sa_")] = value
    if not 0.0 <= (out["theta"] or 0.0) < 1.0 or not 0.0 < out["omega"] < 2.0:
        raise InputError(f"-ffdem_sa_theta must lie in [0, 1) and -ffdem_sa_omega in (0, 2): {out}")
    if (out["max_coarse"] or 1) < 1 or out["max_levels"] < 1:
        raise InputError(f"-ffdem_sa_max_coarse and -ffdem_sa_max_levels must be ≥ 1: {out}")
    return out


@dataclass
class Hierarchy:
    """The PETSc matrices of a distributed hierarchy, finest first.

    ``interpolations[l]`` maps level l + 1 to level l (``P_l``);
    ``operators[l]`` is level l + 1's ``P_lᵀ A_l P_l``; level 0 is the
    caller's matrix. ``info``: sizes and set-up figures per level.
    """

    interpolations: list[Any]
    operators: list[Any]
    info: dict[str, Any]

    def destroy(self) -> None:
        for m in self.interpolations + self.operators:
            m.destroy()


def _baij(PETSc: Any, comm: Any, rows: Rows, n_cols_local: int | None = None) -> Any:
    """This rank's rows as a distributed BAIJ matrix: square (and symmetric) or a prolongator."""
    cols = None if n_cols_local is None else (n_cols_local, rows.n_cols)
    n = int(rows.offsets[-1])
    return create_baij(PETSc, comm, n, rows.indptr, rows.cols, rows.values, cols=cols)


def build_hierarchy(
    PETSc: Any,
    comm: Any,
    fine: Rows,
    B: FloatArray,
    theta: float | None = None,
    omega: float = OMEGA,
    max_coarse: int | None = None,
    max_levels: int = MAX_LEVELS,
) -> Hierarchy:
    """ffdem's smoothed-aggregation levels below the distributed operator ``fine`` (collective).

    Parameters
    ----------
    PETSc : module
    comm : petsc4py.PETSc.Comm
    fine : Rows
        This rank's rows of the fine operator (6 × 6 blocks, constraints as
        identity rows), as given to PETSc.
    B : (6k, 6) float
        This rank's rows of the near-null space (the rigid-body modes).
    theta, omega, max_coarse, max_levels
        Strength threshold, Jacobi weight, coarsest size (block rows over all
        ranks) and level cap, as ffdem's serial AMG. ``theta`` and
        ``max_coarse`` None: the serial defaults, or, where at least
        :data:`~ffdem.solvers.amg.FILTER_WEAK_FRACTION` of the fine
        connections are weak (an anisotropic lattice), the serial AMG's
        anisotropic ones with the smoothing filtered to the strong graph.

    Returns
    -------
    Hierarchy
        Its matrices are this rank's parts of PETSc BAIJ matrices.
    """
    mpi = comm.tompi4py()
    try:
        import numba  # noqa: F401 - the levels are built by ffdem's numba block kernels
    except ImportError:
        raise InputError("petsc_solver='sa' needs numba (pip install 'ffdem[petsc]')") from None
    if fine.values.shape[1:] != (6, 6):
        raise InputError(RIGID_ONLY)
    if B.shape != (6 * fine.n_rows(), 6):
        raise InputError(f"petsc_solver='sa' needs 6 near-null modes per DOF row, got {B.shape}")
    weak = weak_fraction(mpi, fine, THETA if theta is None else theta)
    anisotropic = weak >= FILTER_WEAK_FRACTION
    # The serial AMG's anisotropic defaults (solvers/amg.py), where the user set none.
    theta = (ANISOTROPIC_THETA if anisotropic else THETA) if theta is None else theta
    if max_coarse is None:
        max_coarse = ANISOTROPIC_MAX_COARSE if anisotropic else MAX_COARSE
    aggs, strong = aggregations(mpi, fine, theta, max_coarse, max_levels)
    interp, ops = [], []
    sizes, rhos = [int(fine.offsets[-1])], []
    rows = fine
    for agg, graph in zip(aggs, strong, strict=True):
        level = coarsen(mpi, rows, B, agg, omega, graph if anisotropic else None)
        interp.append(_baij(PETSc, comm, level.P, int(agg.shape[1])))
        ops.append(_baij(PETSc, comm, level.coarse))
        rows, B = level.coarse, level.B
        sizes.append(int(rows.offsets[-1]))
        rhos.append(level.rho)
        log.debug("sa level %d: %d block rows, rho %.4g", len(sizes) - 1, sizes[-1], level.rho)
        del level  # PETSc holds the prolongator's copy: the next level's set-up runs without it
    info = {"levels": len(sizes), "block_rows": sizes, "rho": rhos, "weak_fraction": weak,
            "filtered": anisotropic, "theta": theta, "max_coarse": max_coarse}  # fmt: skip
    return Hierarchy(interp, ops, info)


def hierarchy_for(
    PETSc: Any,
    comm: Any,
    rows: tuple[IntArray, IntArray, FloatArray],
    offsets: IntArray,
    near: FloatArray,
    petsc_options: Any = None,
) -> Hierarchy:
    """:func:`build_hierarchy` of a rank's assembled rows, its parameters from PETSc's options.

    Parameters
    ----------
    rows : (indptr, indices, values)
        This rank's block rows of the fine operator (global block columns,
        constraints applied), as given to PETSc.
    offsets : (P + 1,) int
        Rank r owns block rows ``offsets[r] .. offsets[r + 1] − 1``.
    near : (6k, 6) float
        The rigid-body mode rows of the owned blocks.
    petsc_options : dict or str, optional
        The solve's ``petsc_options``; ``-ffdem_sa_*`` set the parameters
        (:data:`PARAMETERS`).

    Raises
    ------
    InputError
        Rows that are not 6 × 6 blocks (deformable blocks), or bad parameters.
    """
    from .petsc_options import parse_options

    indptr, indices, values = rows
    offsets = np.asarray(offsets, dtype=np.int64)
    fine = Rows(np.asarray(indptr, dtype=np.int64), np.asarray(indices, dtype=np.int64),
                values, offsets, int(offsets[-1]))  # fmt: skip
    par = parameters(PETSc, parse_options(petsc_options))
    return build_hierarchy(PETSc, comm, fine, near, **par)


def configure_pc(PETSc: Any, pc: Any, hierarchy: Hierarchy) -> None:
    """Make ``pc`` a PCMG V-cycle over ``hierarchy`` (before ``setFromOptions``).

    PETSc numbers the levels from the coarsest (0); ffdem's level l is PETSc's
    ``n − 1 − l``. The finest level's operator is the KSP's own. The
    smoothers and the coarse solve take their options (``mg_levels_*``,
    ``mg_coarse_*``) at ``setFromOptions``. Without levels (a model of at
    most ``max_coarse`` block rows) the PC is the redundant LU itself.
    """
    n = len(hierarchy.operators) + 1
    if n == 1:  # the whole model is at most max_coarse block rows: the coarse LU alone
        pc.setType("redundant")  # PETSc's default inside: preonly + LU, on every rank
        return
    pc.setType("mg")
    pc.setMGLevels(n)
    pc.setMGType(PETSc.PC.MGType.MULTIPLICATIVE)
    pc.setMGCycleType(PETSc.PC.MGCycleType.V)
    for level, P in enumerate(hierarchy.interpolations):
        pc.setMGInterpolation(n - 1 - level, P)
    for level, A in enumerate(hierarchy.operators, start=1):
        j = n - 1 - level
        ksp = pc.getMGCoarseSolve() if j == 0 else pc.getMGSmoother(j)
        ksp.setOperators(A, A)

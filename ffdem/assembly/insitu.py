"""In-situ stress: the internal force of the initial state and its equilibrium check.

The state itself (``τ₀ = σ n`` at the contact points, ``σ₀`` of the blocks)
is described in :mod:`ffdem.laws.insitu`. The internal force of the initial
state, ``F₀ = Σ_p w_p Bᵀ τ₀`` plus ``V σ₀`` on the strain DOFs, must balance
the model's loads on every DOF that is not constrained; :func:`initial_forces` computes it and
:func:`check_initial_equilibrium` raises :class:`~ffdem.InputError` naming
the net unbalanced force otherwise. A later solve then starts from that
state: ``K Δq = F − F₀`` (docs/models.md, "In-situ stress").
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from ..laws.continuum import tensor_to_voigt
from . import deformable as dfm


def initial_forces(
    system: BlockSystem, tau0: FloatArray, sigma0: FloatArray, deformable: np.ndarray
) -> FloatArray:
    """Internal force (N, 12) of the initial state: joints, plus ``V σ₀`` on strain DOFs."""
    F0 = dfm.gather_point_forces(system, tau0)
    F0[deformable, 6:] += system.volumes[deformable, None] * tensor_to_voigt(sigma0[deformable])
    return F0


def external_forces(loads: FloatArray, load_dyads: FloatArray) -> FloatArray:
    """External loads (N, 12): forces and moments, then their strain-conjugate part."""
    return np.hstack([loads, dfm.strain_loads(load_dyads)])


def check_initial_equilibrium(
    residual: FloatArray, free: np.ndarray, scale: float, tol: float = 1e-6
) -> None:
    """Raise :class:`InputError` unless ``residual`` (N, 12) vanishes on ``free`` (N, 12).

    ``scale`` is the load magnitude the imbalance is measured against (N).
    """
    r = np.where(free, residual, 0.0)
    worst = float(np.abs(r).max(initial=0.0))
    if worst <= tol * max(scale, 1e-300):
        return
    net = r[:, :3].sum(axis=0)
    blk = int(np.argmax(np.abs(r).max(axis=1)))
    raise InputError(
        "the initial stress is not in equilibrium with the model's loads and supports: "
        f"net unbalanced force {np.array2string(net, precision=4)} N on the free DOFs; "
        f"largest imbalance at block {blk}: {np.array2string(r[blk, :6], precision=4)} "
        f"(force N, moment N·m; relative {worst / max(scale, 1e-300):.2e} > {tol:g})"
    )

"""In-situ (initial) stress: the joint tractions and block stresses of a stressed state.

``model.set_initial_stress(sigma)`` describes a stress field σ(x) that the
model carries before any displacement (3DEC's ``insitu``). It enters as

- an initial traction ``τ₀(p) = σ(p) n`` at every contact point (n from
  ``pairs[:, 0]`` to ``pairs[:, 1]``, tension positive, the same convention
  as the spring traction τ = D δ, to which it is added);
- an initial block stress ``σ₀ = σ(x_c)`` of every deformable block (the
  block average for a field linear in position), added to ``C : ε``.

The internal force of the initial state, ``F₀ = Σ_p w_p Bᵀ τ₀`` plus
``V σ₀`` on the strain DOFs, must balance the model's loads on every DOF
that is not constrained; :func:`initial_forces` computes it and
:func:`check_initial_equilibrium` raises :class:`~ffdem.InputError` naming
the net unbalanced force otherwise. A later solve then starts from that
state: ``K Δq = F − F₀`` (docs/models.md, "In-situ stress").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from ..laws.continuum import tensor_to_voigt
from . import deformable as dfm


def evaluate_stress(
    sigma: FloatArray | Callable[[FloatArray], FloatArray], points: FloatArray
) -> FloatArray:
    """σ at points (k, 3) as (k, 3, 3), from a (3, 3) tensor or a callable; checked."""
    k = len(points)
    if callable(sigma):
        val = np.asarray(sigma(points), dtype=np.float64)
    else:
        arr = np.asarray(sigma, dtype=np.float64)
        if arr.shape != (3, 3):
            raise InputError(
                f"initial stress must be a (3, 3) tensor or a callable, got {arr.shape}"
            )
        val = np.broadcast_to(arr, (k, 3, 3))
    if val.shape != (k, 3, 3):
        raise InputError(f"initial stress must be (3, 3) or return ({k}, 3, 3), got {val.shape}")
    if not np.all(np.isfinite(val)):
        raise InputError("initial stress has non-finite values")
    asym = np.abs(val - np.swapaxes(val, 1, 2)).max(initial=0.0)
    if asym > 1e-9 * max(np.abs(val).max(initial=0.0), 1e-300):
        raise InputError(f"initial stress must be symmetric (max |σ − σᵀ| = {asym:.3g} Pa)")
    return np.array(val)


def initial_state(system: BlockSystem, sigma: Any) -> tuple[FloatArray, FloatArray]:
    """Contact-point tractions τ₀ (Q, 3), Pa, and block stresses σ₀ (N, 3, 3), Pa."""
    c = system.contacts
    s_pts = evaluate_stress(sigma, c.qp_points)
    tau0 = np.einsum("qij,qj->qi", s_pts, c.normals[c.qp_face])
    return tau0, evaluate_stress(sigma, system.centroids)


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

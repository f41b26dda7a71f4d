"""In-situ (initial) stress: the stressed state a model starts from.

``model.set_initial_stress(sigma)`` describes a stress field σ(x) that the
model carries before any displacement (3DEC's ``insitu``). It enters as

- an initial traction ``τ₀(p) = σ(p) n`` at every contact point (n from
  ``pairs[:, 0]`` to ``pairs[:, 1]``, tension positive: the convention of the
  spring traction τ = D δ, to which it is added);
- an initial block stress ``σ₀ = σ(x_c)`` of every deformable block (the
  block average for a field linear in position), added to ``C : ε``.

Its internal force and equilibrium check are in :mod:`ffdem.assembly.insitu`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray


@dataclass(frozen=True, eq=False)
class InitialState:
    """The in-situ state of a model and the loads it was set against.

    Attributes
    ----------
    tractions : (Q, 3) float, Pa
        ``σ(p) n`` at every contact quadrature point.
    block_stress : (N, 3, 3) float, Pa
        ``σ(x_c)`` of every block (used for deformable blocks).
    loads : (N, 6) float, N and N·m
        The model's loads when the state was set (what it must balance).
    load_dyads : (N, 3, 3) float, N·m
        Their Love–Weber dyads.
    tol : float
        Accepted relative imbalance.
    """

    tractions: FloatArray
    block_stress: FloatArray
    loads: FloatArray
    load_dyads: FloatArray
    tol: float


def evaluate_stress(
    sigma: FloatArray | Callable[[FloatArray], FloatArray], points: FloatArray
) -> FloatArray:
    """σ at points (k, 3) as (k, 3, 3), from a (3, 3) tensor or a callable; checked."""
    k = len(points)
    if callable(sigma):
        val = _real(sigma(points), "initial stress (the callable's result)")
    else:
        arr = _real(sigma, "initial stress")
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


def _real(values: Any, what: str) -> FloatArray:
    """``values`` as float64, or an InputError naming ``what``.

    A string (``"geostatic"``), ``None``, complex numbers or a ragged nested
    list are refused here by name; ``np.asarray(..., float)`` would raise a
    bare ``ValueError`` or drop the imaginary part.
    """
    if isinstance(values, (str, bytes)) or values is None:
        raise InputError(
            f"{what} must be numbers, got {values!r}: give a (3, 3) tensor (Pa) or a callable "
            "f(points (q, 3)) -> (q, 3, 3), e.g. a geostatic σ_zz = ρ g (z − z_top), "
            'σ_xx = σ_yy = K0 σ_zz (docs/models.md, "In-situ stress")'
        )
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InputError(f"{what} must be a regular array of numbers: {exc}") from exc
    if arr.dtype.kind not in "biuf":
        got = "complex values" if arr.dtype.kind == "c" else f"an array of {arr.dtype}"
        raise InputError(f"{what} must be real numbers, got {got}")
    return np.asarray(arr, dtype=np.float64)


def initial_state(system: BlockSystem, sigma: Any) -> tuple[FloatArray, FloatArray]:
    """Contact-point tractions τ₀ (Q, 3), Pa, and block stresses σ₀ (N, 3, 3), Pa."""
    c = system.contacts
    s_pts = evaluate_stress(sigma, c.qp_points)
    tau0 = np.einsum("qij,qj->qi", s_pts, c.normals[c.qp_face])
    return tau0, evaluate_stress(sigma, system.centroids)

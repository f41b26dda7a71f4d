"""Isotropic elasticity of constant-strain blocks, and the bonding-spring calibration.

Strain and stress use Voigt order ``(xx, yy, zz, yz, xz, xy)`` with
**engineering** shear strains ``γ = 2 ε`` in the strain vector, so that
``σ_voigt = C e`` and the strain energy is ``½ V eᵀ C e``.

A lattice of constant-strain blocks joined by face springs is a series
arrangement: on a regular cubic lattice of spacing h (docs/theory.md,
"Deformable blocks"),

- uniaxial stress: ``1/E = 1/E_b + 1/(k_n h)``;
- lateral strain: joints normal to the lateral directions carry no stress, so
  ``ν/E = ν_b/E_b``;
- simple shear: ``1/G = 1/G_b + 2/(k_s h)`` (two joint families slip).

:func:`bonding_calibration` solves these for ``k_n = α E/h``; the lattice then
has exactly the compliance of the isotropic (E, ν) continuum on regular grids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.faces import FloatArray

#: Default bonding factor as a multiple of the smallest admissible α
#: (:func:`min_alpha`): the error of the seed case grows about linearly with α
#: while AMG iterations stay flat down to 1.008 α_min (measured, docs/theory.md,
#: "Choosing α"), so the default sits 5 % above the bound.
DEFAULT_ALPHA_MARGIN = 1.05


def min_alpha(nu: float) -> float:
    """Smallest α for which ``ν_b = ν α/(α − 1)`` stays in (−1, 0.5) and E_b finite.

    ``1/(1 − 2ν)`` for ν ≥ 0, ``1/(1 + ν)`` for ν < 0 (α = 1 is the rigid-block limit).
    """
    return 1.0 / (1.0 - 2.0 * nu) if nu >= 0 else 1.0 / (1.0 + nu)


def default_alpha(nu: float) -> float:
    """The default bonding factor ``DEFAULT_ALPHA_MARGIN × min_alpha(ν)``."""
    return DEFAULT_ALPHA_MARGIN * min_alpha(nu)


def isotropic_C(E: float, nu: float) -> FloatArray:
    """Isotropic 6 × 6 elasticity matrix (Voigt, engineering shear), Pa.

    Parameters
    ----------
    E : float, Pa
    nu : float, in (-1, 0.5)
    """
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    C = np.zeros((6, 6))
    C[:3, :3] = lam
    C[[0, 1, 2], [0, 1, 2]] = lam + 2.0 * mu
    C[[3, 4, 5], [3, 4, 5]] = mu
    return C


def check_moduli(E: float, nu: float, what: str = "block") -> tuple[float, float]:
    """Validated (E, ν) as floats; raises :class:`InputError` naming ``what``."""
    try:
        E_f, nu_f = float(E), float(nu)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} E and nu must be numbers, got {E!r}, {nu!r}") from exc
    if not (np.isfinite(E_f) and E_f > 0):
        raise InputError(f"{what} Young's modulus E must be positive and finite, got {E!r}")
    if not (-1.0 < nu_f < 0.5):
        raise InputError(f"{what} Poisson's ratio nu must lie in (-1, 0.5), got {nu!r}")
    return E_f, nu_f


@dataclass(frozen=True)
class BondingCalibration:
    """Block moduli and bonding springs that together represent a continuum.

    Attributes
    ----------
    E_b, nu_b : float
        Young's modulus (Pa) and Poisson's ratio of the blocks.
    kn, ks : float, Pa/m
        Normal and shear stiffness of the joints.
    alpha : float
        ``k_n h / E``.
    """

    E_b: float
    nu_b: float
    kn: float
    ks: float
    alpha: float


def bonding_calibration(
    E: float, nu: float, spacing: float, alpha: float | None = None
) -> BondingCalibration:
    """Blocks and joints in series that reproduce the isotropic (E, ν) continuum.

    With ``k_n = α E / h``: ``E_b = E α / (α − 1)``, ``ν_b = ν E_b / E`` and
    ``k_s = 2 / (h (1/G − 1/G_b))``. Exact for homogeneous states of a
    regular cubic lattice of side h. For inhomogeneous fields the bonding
    springs add an error that grows with α (they penalise the jumps of the
    piecewise-affine field, which a strain gradient needs), while α near
    :func:`min_alpha` makes the blocks nearly incompressible (ν_b → 0.5)
    and the system harder to solve; ``alpha=None`` takes :func:`default_alpha`.

    Raises
    ------
    InputError
        ``alpha ≤ 1``, or an α too small for ν (``ν_b`` must stay below 0.5,
        i.e. ``α > 1 / (1 − 2ν)``).
    """
    E, nu = check_moduli(E, nu, "continuum")
    h = float(spacing)
    if not (np.isfinite(h) and h > 0):
        raise InputError(f"spacing must be positive and finite, got {spacing!r}")
    a = default_alpha(nu) if alpha is None else float(alpha)
    if not (np.isfinite(a) and a > 1.0):
        raise InputError(f"bonding factor alpha must be > 1, got {alpha!r}")
    E_b = E * a / (a - 1.0)
    nu_b = nu * E_b / E
    if not (-1.0 < nu_b < 0.5):
        raise InputError(
            f"alpha = {a:g} gives block Poisson's ratio {nu_b:.4f} outside (-1, 0.5) for "
            f"nu = {nu:g}; use alpha > {1.0 / (1.0 - 2.0 * nu):.4g}"
        )
    G = E / (2.0 * (1.0 + nu))
    G_b = E_b / (2.0 * (1.0 + nu_b))
    if not G_b > G:
        raise InputError(f"alpha = {a:g} gives block shear modulus {G_b:g} <= G = {G:g}")
    ks = 2.0 / (h * (1.0 / G - 1.0 / G_b))
    return BondingCalibration(E_b=E_b, nu_b=nu_b, kn=a * E / h, ks=ks, alpha=a)


def voigt_to_tensor(v: FloatArray, engineering: bool) -> FloatArray:
    """(..., 6) Voigt vectors to (..., 3, 3) symmetric tensors.

    ``engineering=True`` halves the shear entries (strains with γ = 2ε).
    """
    f = 0.5 if engineering else 1.0
    out = np.empty(v.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = v[..., 0], v[..., 1], v[..., 2]
    out[..., 1, 2] = out[..., 2, 1] = f * v[..., 3]
    out[..., 0, 2] = out[..., 2, 0] = f * v[..., 4]
    out[..., 0, 1] = out[..., 1, 0] = f * v[..., 5]
    return out


def tensor_to_voigt(t: FloatArray) -> FloatArray:
    """(..., 3, 3) tensors to (..., 6) Voigt vectors of their symmetric part (no factor 2)."""
    s = 0.5 * (t + np.swapaxes(t, -1, -2))
    return np.stack(
        [s[..., 0, 0], s[..., 1, 1], s[..., 2, 2], s[..., 1, 2], s[..., 0, 2], s[..., 0, 1]],
        axis=-1,
    )

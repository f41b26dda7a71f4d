"""Constitutive laws of the face springs.

A law gives the traction ``τ`` (Pa) on a contact face as a function of the
relative displacement ``δ`` (m) of the two blocks at a face integration point,
in the face frame: ``τ_n = k_n δ_n``, ``τ_s = k_s δ_s`` while elastic. The
stiffnesses ``k_n`` and ``k_s`` are per unit contact area (Pa/m). Normal
traction is tension positive: ``δ_n > 0`` opens the joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import InputError


def _number(name: str, value: float, *, allow_zero: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {kind} and finite, got {value!r}")
    return v


def _positive(name: str, value: float) -> float:
    return _number(name, value, allow_zero=False)


def _non_negative(name: str, value: float) -> float:
    return _number(name, value, allow_zero=True)


def _angle(name: str, value: float, upper: float = 90.0) -> float:
    v = _non_negative(name, value)
    if v >= upper:
        raise InputError(f"{name} must be below {upper:g} degrees, got {value!r}")
    return v


@dataclass(frozen=True)
class Elastic:
    """Linear elastic face springs.

    Parameters
    ----------
    kn, ks : float, Pa/m
        Normal and shear stiffness per unit contact area; both must be
        positive and finite.

    Notes
    -----
    Lattice facts (docs/theory.md §4 and §12.2). For a cubic lattice of rigid cubes of side h,
    uniaxial strain and simple shear give

        E_eff = k_n h,   ν_eff = 0,   G_eff = k_s h / 2,

    so the lattice is isotropic only when k_s = k_n. Poisson's effect cannot
    be represented: C₁₂ = 0 because the six faces of a rigid block deform
    independently. This is the seed paper's observation of too-small lateral
    displacements. Random Voronoi lattices cap ν_eff at 1/4.
    """

    kn: float
    ks: float
    #: ``(E, ν, h)`` when made by :meth:`from_continuum`, else None; deformable
    #: blocks read it to represent that continuum (docs/theory.md).
    continuum: tuple[float, float, float] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kn", _positive("kn", self.kn))
        object.__setattr__(self, "ks", _positive("ks", self.ks))

    #: Elastic laws need one linear solve and no Newton iterations.
    is_elastic = True

    @classmethod
    def from_continuum(cls, E: float, nu: float, spacing: float) -> Elastic:
        """Springs that give a cubic lattice of side ``spacing`` the moduli E and G.

        Sets ``kn = E / h`` and ``ks = 2 G / h`` with ``G = E / (2 (1 + ν))``.

        The lattice then has Young's modulus E and shear modulus G, but its
        effective Poisson's ratio is **0** whatever ``nu`` is: a rigid-block
        lattice has no Poisson coupling (C₁₂ = 0). ``nu`` only sets G. See the
        class notes.

        Parameters
        ----------
        E : float, Pa
        nu : float
            Poisson's ratio of the continuum, in (-1, 0.5).
        spacing : float, m
            Block size h.
        """
        E = _positive("E", E)
        h = _positive("spacing", spacing)
        try:
            nu_f = float(nu)
        except (TypeError, ValueError) as exc:
            raise InputError(f"nu must be a number, got {nu!r}") from exc
        if not (-1.0 < nu_f < 0.5):
            raise InputError(f"nu must lie in (-1, 0.5), got {nu!r}")
        G = E / (2.0 * (1.0 + nu_f))
        return cls(kn=E / h, ks=2.0 * G / h, continuum=(E, nu_f, h))


@dataclass(frozen=True)
class NoTension:
    """Elastic while closed; an open point (``δ_n > 0``) carries no traction.

    Parameters
    ----------
    kn, ks : float, Pa/m
    """

    kn: float
    ks: float
    is_elastic = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "kn", _positive("kn", self.kn))
        object.__setattr__(self, "ks", _positive("ks", self.ks))


@dataclass(frozen=True)
class MohrCoulomb:
    """Mohr–Coulomb joint with tension cut-off, evaluated at every face point.

    Parameters
    ----------
    kn, ks : float, Pa/m
    friction_angle : float, degrees
    cohesion : float, Pa
    tensile_strength : float, Pa
        0 gives a no-tension joint.
    dilation_angle : float, degrees
    residual_cohesion, residual_tensile_strength : float, Pa
        Strengths of a point after it has failed in tension or shear.
    """

    kn: float
    ks: float
    friction_angle: float
    cohesion: float = 0.0
    tensile_strength: float = 0.0
    dilation_angle: float = 0.0
    residual_cohesion: float = 0.0
    residual_tensile_strength: float = 0.0
    is_elastic = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "kn", _positive("kn", self.kn))
        object.__setattr__(self, "ks", _positive("ks", self.ks))
        object.__setattr__(self, "friction_angle", _angle("friction_angle", self.friction_angle))
        object.__setattr__(self, "dilation_angle", _angle("dilation_angle", self.dilation_angle))
        for name in ("cohesion", "tensile_strength", "residual_cohesion"):
            object.__setattr__(self, name, _non_negative(name, getattr(self, name)))
        object.__setattr__(
            self,
            "residual_tensile_strength",
            _non_negative("residual_tensile_strength", self.residual_tensile_strength),
        )
        if self.residual_cohesion > self.cohesion:
            raise InputError(
                f"residual_cohesion {self.residual_cohesion} exceeds cohesion {self.cohesion}"
            )
        if self.residual_tensile_strength > self.tensile_strength:
            raise InputError(
                f"residual_tensile_strength {self.residual_tensile_strength} exceeds "
                f"tensile_strength {self.tensile_strength}"
            )
        if self.dilation_angle > self.friction_angle:
            raise InputError(
                f"dilation_angle {self.dilation_angle} exceeds friction_angle {self.friction_angle}"
            )


JointLaw = Elastic | NoTension | MohrCoulomb

"""Constitutive laws of the face springs.

A law gives the traction ``τ`` (Pa) on a contact face as a function of the
relative displacement ``δ`` (m) of the two blocks at a face integration point,
in the face frame: ``τ_n = k_n δ_n``, ``τ_s = k_s δ_s`` while elastic. The
stiffnesses ``k_n`` and ``k_s`` are per unit contact area (Pa/m). Normal
traction is tension positive: ``δ_n > 0`` opens the joint.
"""

from __future__ import annotations

import functools
import math
import numbers
import warnings
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, TypeVar

import numpy as np

from ..errors import InputError
from ..keywords import check_known

_Law = TypeVar("_Law")

#: An angle above 0 and below this (degrees) is most likely a value in radians
#: (every angle in (0, π/2] rad is below 1.6): it is accepted, with a warning.
RADIANS_SUSPECT = 1.6


def _named_parameters(cls: type[_Law]) -> type[_Law]:
    """Make the dataclass ``__init__`` of a law check its arguments by name first.

    A misspelled keyword (``friction=30``) is then an :class:`InputError` that
    names it and the closest parameter, not the plain ``TypeError`` of a
    dataclass; a missing or doubly given parameter is named the same way.
    """
    init: Callable[..., None] = cls.__init__
    names = [f.name for f in fields(cls) if f.init]  # type: ignore[arg-type]
    required = [f.name for f in fields(cls) if f.init and _no_default(f)]  # type: ignore[arg-type]
    what = f"{cls.__name__} parameter"

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        check_known(kwargs, names, what)
        if len(args) > len(names):
            raise InputError(
                f"{cls.__name__} takes at most {len(names)} parameters "
                f"({', '.join(names)}), got {len(args)}"
            )
        twice = sorted(set(names[: len(args)]) & set(kwargs))
        if twice:
            raise InputError(f"{cls.__name__}: {twice} given by position and by name")
        missing = [n for n in required if n not in names[: len(args)] and n not in kwargs]
        if missing:
            raise InputError(f"{cls.__name__}: missing parameter(s) {missing}")
        init(self, *args, **kwargs)

    cls.__init__ = __init__  # type: ignore[method-assign]
    return cls


def _no_default(f: Any) -> bool:
    return f.default is MISSING and f.default_factory is MISSING


def _real(value: Any) -> bool:
    """A real number: Python or numpy ints and floats (0-d arrays too); not a bool or a string."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.dtype.kind in "iuf"
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(name: str, value: Any, *, allow_zero: bool) -> float:
    # Strings and bools are refused although float() takes them: "1e9" is a
    # quoting slip and True would silently be a stiffness of 1 Pa/m.
    if not _real(value):
        raise InputError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {kind} and finite, got {value!r}")
    return v


def _positive(name: str, value: float) -> float:
    return _number(name, value, allow_zero=False)


def _non_negative(name: str, value: float) -> float:
    return _number(name, value, allow_zero=True)


def _angle(name: str, value: float, upper: float = 90.0) -> float:
    """An angle in degrees in [0, upper); one in (0, 1.6) warns that it looks like radians."""
    v = _non_negative(name, value)
    if v >= upper:
        raise InputError(f"{name} must be below {upper:g} degrees, got {value!r}")
    if 0.0 < v < RADIANS_SUSPECT:
        # stacklevel 5: _angle ← __post_init__ ← dataclass __init__ ← checking __init__ ← user
        warnings.warn(
            f"{name} = {v:g} degrees is tiny: angles are in degrees; if {v:g} is in radians, "
            f"pass {name}={math.degrees(v):.4g}",
            UserWarning,
            stacklevel=5,
        )
    return v


@_named_parameters
@dataclass(frozen=True)
class Elastic:
    """Linear elastic face springs.

    Parameters
    ----------
    kn, ks : float, Pa/m
        Normal and shear stiffness per unit contact area; both must be
        positive and finite real numbers (Python or numpy; a string or a bool
        is an :class:`~ffdem.errors.InputError` naming the parameter, as is an
        unknown keyword, with the closest parameter name).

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
        if not _real(nu):
            raise InputError(f"nu must be a number, got {nu!r} ({type(nu).__name__})")
        nu_f = float(nu)
        if not (-1.0 < nu_f < 0.5):
            raise InputError(f"nu must lie in (-1, 0.5), got {nu!r}")
        G = E / (2.0 * (1.0 + nu_f))
        return cls(kn=E / h, ks=2.0 * G / h, continuum=(E, nu_f, h))


@_named_parameters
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


@_named_parameters
@dataclass(frozen=True)
class MohrCoulomb:
    """Mohr–Coulomb joint with tension cut-off, evaluated at every face point.

    Parameters
    ----------
    kn, ks : float, Pa/m
    friction_angle : float, degrees
        In [0, 90). A value above 0 and below 1.6 (:data:`RADIANS_SUSPECT`) is
        accepted with a ``UserWarning``: every angle of (0, π/2] radians lies
        there, so it is most likely radians passed by mistake.
    cohesion : float, Pa
    tensile_strength : float, Pa
        0 gives a no-tension joint.
    dilation_angle : float, degrees
        In [0, friction_angle]; warns like ``friction_angle``.
    residual_cohesion, residual_tensile_strength : float, Pa
        Strengths of a point after it has failed in tension or shear.

    Every parameter must be a real number (Python or numpy; not a string or a
    bool), and an unknown keyword is refused naming the closest parameter
    (:class:`~ffdem.errors.InputError`), as for :class:`Elastic` and
    :class:`NoTension`.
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

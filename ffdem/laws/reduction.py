"""Strength reduction of joint laws: the laws of a model at a trial factor of safety F.

The factor of safety of 3DEC, UDEC and FLAC (Dawson, Roth & Drescher 1999,
*Géotechnique* 49(6)) divides the strengths of the joints by F and asks whether
the model still stands under its full loads:

    tan φ_F = tan φ / F,   c_F = c / F,   σ_t,F = σ_t / F,   ψ_F = min(ψ, φ_F),

with the residual cohesion and tensile strength divided alike, so that a point
that fails keeps the same proportion of its (reduced) peak strength.

The dilation rule ψ_F = min(ψ, φ_F) is made for F ≥ 1, where it only caps ψ
so that no joint dilates more than it rubs. A trial at F < 1 *strengthens*
the joints (the factor of safety of a model that does not stand is below 1),
and there the cap leaves ψ_F = ψ while φ_F grows: an associative joint
(ψ = φ) becomes non-associative, so the trial answers another question than
the design joints pose, and the two routes of :func:`ffdem.factor_of_safety`
part (the lower-bound program is exact only for associative joints; with ψ_F <
φ_F the incremental trial depends on the stress path and the in-situ
clamping). The default rule (``dilation="auto"``) therefore scales the
dilation with the friction below F = 1,

    tan ψ_F = tan ψ / F   (F < 1),   ψ_F = min(ψ, φ_F)   (F ≥ 1),

which is continuous at F = 1, keeps ψ = 0 at 0 and ψ = φ at φ_F for every F,
and never exceeds φ_F. ``dilation="cap"`` applies 3DEC's cap at every F. Only
:class:`~ffdem.laws.joint_laws.MohrCoulomb` has strengths to reduce: an
:class:`~ffdem.laws.joint_laws.Elastic` bond and the unlimited shear of
:class:`~ffdem.laws.joint_laws.NoTension` stay as they are. The stiffnesses are
never changed. Everything here is a pure function of laws and index arrays;
:func:`ffdem.factor_of_safety` builds the reduced copy of a model from it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from .joint_laws import JointLaw, MohrCoulomb

__all__ = [
    "DILATION",
    "PARTS",
    "check_dilation",
    "check_factor",
    "check_parts",
    "has_strength",
    "reduce_law",
    "reduced_groups",
]

#: Dilation rules: ``"auto"`` (the cap for F ≥ 1, tan ψ scaled with tan φ below 1)
#: and ``"cap"`` (ψ_F = min(ψ, φ_F) at every F).
DILATION = ("auto", "cap")

#: The strengths that can be reduced: friction (tan φ, and ψ capped at φ_F),
#: cohesion (peak and residual), tensile strength (peak and residual).
PARTS = ("friction", "cohesion", "tension")


def check_parts(parts: Any) -> tuple[str, ...]:
    """``parts`` (a name or a sequence of names from :data:`PARTS`) as a sorted tuple.

    Raises
    ------
    InputError
        An empty selection, or a name that is not in :data:`PARTS`.
    """
    names = [parts] if isinstance(parts, str) else parts
    if not isinstance(names, Iterable) or isinstance(names, bytes):
        raise InputError(
            f"reduce must be a name or a sequence of names from {PARTS}, got {parts!r}"
        )
    out = list(names)
    bad = [p for p in out if not isinstance(p, str) or p not in PARTS]
    if bad:
        raise InputError(f"reduce: unknown strength {bad[0]!r}; use names from {PARTS}")
    if not out:
        raise InputError(f"reduce is empty: name at least one strength of {PARTS}")
    return tuple(p for p in PARTS if p in out)


def check_factor(factor: Any) -> float:
    """A finite positive real F, else an InputError naming it."""
    ok = isinstance(factor, (int, float, np.integer, np.floating)) and not isinstance(
        factor, (bool, np.bool_)
    )
    if not (ok and math.isfinite(float(factor)) and factor > 0):
        raise InputError(f"the strength reduction factor must be finite and > 0, got {factor!r}")
    return float(factor)


def check_dilation(rule: Any) -> str:
    """``rule`` if it is one of :data:`DILATION`, else an InputError naming it."""
    if not isinstance(rule, str) or rule not in DILATION:
        raise InputError(f"dilation must be one of {DILATION}, got {rule!r}")
    return rule


def reduced_dilation(psi: float, phi_f: float, factor: float, rule: str = "auto") -> float:
    """ψ_F in degrees: the dilation angle ``psi`` (degrees) at the trial factor ``factor``.

    ``phi_f`` is the reduced friction angle φ_F (degrees). ``"cap"``:
    min(ψ, φ_F); ``"auto"``: the cap for F ≥ 1, ``atan(tan ψ / F)`` for F < 1
    (module docstring: an associative joint stays associative at every F).
    """
    if rule == "auto" and factor < 1.0:
        scaled = math.degrees(math.atan(math.tan(math.radians(psi)) / factor))
        return min(scaled, phi_f)  # min: ψ ≤ φ gives ψ_F ≤ φ_F; it only absorbs rounding
    return min(psi, phi_f)


def has_strength(law: JointLaw, parts: Sequence[str] = PARTS) -> bool:
    """True when dividing ``parts`` of ``law`` by F changes it (a Mohr–Coulomb law
    with φ > 0, c > 0 or σ_t > 0 among the strengths named)."""
    if not isinstance(law, MohrCoulomb):
        return False
    return (
        ("friction" in parts and law.friction_angle > 0)
        or ("cohesion" in parts and law.cohesion > 0)
        or ("tension" in parts and law.tensile_strength > 0)
    )


def reduce_law(
    law: JointLaw, factor: float, parts: Sequence[str] = PARTS, dilation: str = "auto"
) -> JointLaw:
    """The law with the strengths named in ``parts`` divided by ``factor``.

    Parameters
    ----------
    law : Elastic, NoTension or MohrCoulomb
        Laws without strength (Elastic, NoTension) are returned unchanged.
    factor : float
        F > 0 (dimensionless); F < 1 strengthens.
    parts : sequence of str
        Names from :data:`PARTS`. ``"friction"``: ``tan φ_F = tan φ / F`` and
        ψ_F by the ``dilation`` rule; ``"cohesion"``: ``c`` and the residual
        cohesion over F; ``"tension"``: the tensile strength and its residual
        over F.
    dilation : {"auto", "cap"}
        :func:`reduced_dilation`'s rule (module docstring).

    Returns
    -------
    JointLaw
        A new law (the argument is frozen and left alone); angles in degrees.
    """
    f = check_factor(factor)
    check_dilation(dilation)
    if not isinstance(law, MohrCoulomb):
        return law
    phi, psi = law.friction_angle, law.dilation_angle
    c, cr = law.cohesion, law.residual_cohesion
    t, tr = law.tensile_strength, law.residual_tensile_strength
    if "friction" in parts:
        phi = math.degrees(math.atan(math.tan(math.radians(phi)) / f))
        psi = reduced_dilation(psi, phi, f, dilation)
    if "cohesion" in parts:
        c, cr = c / f, min(cr / f, c / f)  # min: cr ≤ c survives the rounding of the division
    if "tension" in parts:
        t, tr = t / f, min(tr / f, t / f)
    with warnings.catch_warnings():
        # A strongly reduced φ_F (below 1.6°) is not an angle given in radians.
        warnings.simplefilter("ignore", UserWarning)
        return MohrCoulomb(
            kn=law.kn,
            ks=law.ks,
            friction_angle=phi,
            cohesion=c,
            tensile_strength=t,
            dilation_angle=psi,
            residual_cohesion=cr,
            residual_tensile_strength=tr,
        )


def reduced_groups(
    laws: Sequence[JointLaw],
    law_index: np.ndarray,
    selected: np.ndarray,
    factor: float,
    parts: Sequence[str] = PARTS,
    dilation: str = "auto",
) -> list[tuple[np.ndarray, JointLaw]]:
    """The ``(contacts, reduced law)`` pairs that give the selected contacts their reduced laws.

    Parameters
    ----------
    laws : sequence of JointLaw
        The laws of a model (``Model.laws``).
    law_index : (M,) int
        The law of every contact (``Model.law_index``).
    selected : (M,) bool
        The contacts whose strengths are reduced.
    factor : float
        F > 0.
    parts : sequence of str
        Strengths to reduce (:data:`PARTS`).
    dilation : {"auto", "cap"}
        The dilation rule (:func:`reduce_law`).

    Returns
    -------
    list of ((k,) int, JointLaw)
        One pair per law that has strength among the selected contacts: the
        indices of those contacts and their reduced law, for
        ``Model.set_law(contacts, law)``. Contacts of laws without strength are
        left out (their law does not change).
    """
    out: list[tuple[np.ndarray, JointLaw]] = []
    index = np.asarray(law_index)
    for li in np.unique(index[selected]):
        law = laws[int(li)]
        if not has_strength(law, parts):
            continue
        idx = np.flatnonzero(selected & (index == li))
        out.append((idx, reduce_law(law, factor, parts, dilation)))
    return out

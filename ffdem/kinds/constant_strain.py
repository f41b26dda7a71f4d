"""The constant-strain block: 12 DOFs, ``u(x) = u_c + θ × r + ε r``, ``r = x − x_c``.

A deformable block carries its centroid's translation and rotation and a
symmetric strain ``e`` in Voigt order ``(εxx, εyy, εzz, γyz, γxz, γxy)`` with
engineering shears (docs/theory.md, "Deformable blocks"). Its point map is
``B(r) = [I, −[r]×, E(r)]`` with ``E(r) e = ε r``, its own stiffness ``V C``
on the strains (isotropic C of its E and ν), and the load on its strains the
symmetric part of the load dyads ``Σ r ⊗ F``. The kernels for whole models
of these blocks are :mod:`ffdem.assembly.deformable`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..assembly import deformable as dfm
from ..geometry.faces import FloatArray
from ..laws.continuum import check_moduli, isotropic_C
from .base import RIGID_DOFS, register_kind

#: Strain DOF names, Voigt order with engineering shears.
STRAIN_NAMES = ("exx", "eyy", "ezz", "gyz", "gxz", "gxy")


@register_kind
@dataclass(frozen=True)
class ConstantStrain:
    """A deformable block of uniform strain (12 DOFs).

    Parameters
    ----------
    E : float
        Young's modulus of the block, Pa.
    nu : float
        Poisson's ratio of the block, in (−1, 0.5).

    Raises
    ------
    InputError
        Moduli out of range or not numbers.
    """

    E: float
    nu: float

    name: ClassVar[str] = "constant_strain"
    n_dofs: ClassVar[int] = 12
    dof_names: ClassVar[tuple[str, ...]] = RIGID_DOFS + STRAIN_NAMES
    dof_groups: ClassVar[dict[str, tuple[str, ...]]] = {"strain": STRAIN_NAMES}

    def __post_init__(self) -> None:
        E, nu = check_moduli(self.E, self.nu)
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "nu", nu)

    @property
    def C(self) -> FloatArray:
        """Isotropic elasticity matrix (6, 6), Pa, Voigt order, engineering shears."""
        return isotropic_C(self.E, self.nu)

    def point_map(self, r: FloatArray) -> FloatArray:
        """``[I, −[r]×, E(r)]``, (k, 3, 12)."""
        return dfm.block_B(np.asarray(r, dtype=float))

    def stiffness(self, volumes: FloatArray) -> FloatArray:
        """``V C`` on the strain DOFs, (k, 12, 12)."""
        out = np.zeros((len(volumes), 12, 12))
        out[:, 6:, 6:] = np.asarray(volumes)[:, None, None] * self.C
        return out

    def load_vector(self, forces: FloatArray, dyads: FloatArray) -> FloatArray:
        """Forces, moments and the strain loads ``sym(Σ r ⊗ F)`` in Voigt order, (k, 12)."""
        return np.concatenate([forces, dfm.strain_loads(dyads)], axis=1)

    def mass(self, mass: FloatArray, inertia: FloatArray, volumes: FloatArray) -> FloatArray:
        """(k, 12): rigid masses, and ``m ⟨r²⟩``-like strain masses from the inertia."""
        strain = np.repeat(inertia.sum(axis=1, keepdims=True) / 3.0, 6, axis=1)
        return np.concatenate([np.repeat(mass[:, None], 3, axis=1), inertia, strain], axis=1)

    def __repr__(self) -> str:
        return f"ConstantStrain(E={self.E:g}, nu={self.nu:g})"

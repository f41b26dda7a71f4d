"""The rigid block: 6 DOFs, ``u(x) = u_c + θ × (x − x_c)``.

Its point map is ``B(r) = [I, −[r]×]`` (docs/theory.md §1), it stores no
energy of its own, and its loads are the forces and moments about its
centroid. A model of rigid blocks only runs on the 6-DOF kernels of
:mod:`ffdem.assembly` (model-local lever arms, the numba contact loops): the
fast path every driver takes when :class:`~ffdem.kinds.layout.DofLayout` has
block size 6.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..geometry.faces import FloatArray
from .base import RIGID_DOFS, register_kind, rigid_point_map


@register_kind
@dataclass(frozen=True)
class Rigid:
    """A rigid block (6 DOFs: three translations, three small rotations of the centroid)."""

    name: ClassVar[str] = "rigid"
    n_dofs: ClassVar[int] = 6
    dof_names: ClassVar[tuple[str, ...]] = RIGID_DOFS
    dof_groups: ClassVar[dict[str, tuple[str, ...]]] = {}

    def point_map(self, r: FloatArray) -> FloatArray:
        """``[I, −[r]×]``, (k, 3, 6)."""
        return rigid_point_map(np.asarray(r, dtype=float))

    def stiffness(self, volumes: FloatArray) -> FloatArray:
        """Zero (k, 6, 6): a rigid block stores no energy."""
        return np.zeros((len(volumes), 6, 6))

    def load_vector(self, forces: FloatArray, dyads: FloatArray) -> FloatArray:
        """The forces and moments about the centroid, (k, 6)."""
        return np.asarray(forces, dtype=float).copy()

    def mass(self, mass: FloatArray, inertia: FloatArray, volumes: FloatArray) -> FloatArray:
        """(k, 6): the mass on the translations, the principal inertia on the rotations."""
        return np.concatenate([np.repeat(mass[:, None], 3, axis=1), inertia], axis=1)

    def __repr__(self) -> str:
        return "Rigid()"

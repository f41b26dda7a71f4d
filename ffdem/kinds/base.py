"""The block-kind protocol and its registry.

A block kind says how a block moves and what its own DOFs cost, as a
finite-element family does in scikit-fem: its DOF count and names are class
attributes, and everything else the engine needs comes from four functions of
geometry (docs/architecture.md, "Block kinds"):

- the **point map** ``B(r)`` (3 × n_dofs): the displacement at offset ``r``
  from the block's centroid is ``B(r) q``. A contact point between blocks a
  and b has the relative displacement ``δ = B_b(p − x_b) q_b − B_a(p − x_a) q_a``,
  and the contact stiffness is ``Σ_p w Bᵀ D B``, so any kind joins any other.
- the **internal stiffness** (n_dofs × n_dofs per block, N/m and consistent
  units): 0 for a rigid block, ``V C`` on the strains of a constant-strain one.
- the **load map**: generalised loads from the block's forces and moments
  about its centroid and the dyads ``Σ r ⊗ F`` of the loads on it.
- the **mass** (lumped, per DOF) for dynamic relaxation.

The first six DOFs of every kind are the rigid-body ones ``(ux, uy, uz, rx,
ry, rz)`` with ``B(r)[:, :6] = [I, −[r]×]``: supports, the rigid-body modes
(the AMG near-nullspace, floating models) and mechanism checks act on them
for every kind, because a rigid motion strains nothing. A kind's further DOFs
have names of their own (``exx`` …); :class:`~ffdem.kinds.layout.DofLayout`
gives a model one block size for all its blocks.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
from ..geometry.faces import FloatArray

#: The rigid-body DOFs every kind starts with, in order.
RIGID_DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")


@runtime_checkable
class BlockKind(Protocol):
    """What a block kind defines (see the module notes).

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"rigid"``, ``"constant_strain"``.
    n_dofs : int
        DOFs per block (≥ 6; the first six are :data:`RIGID_DOFS`).
    dof_names : tuple of str
        Names of the DOFs, in order, for ``Model.fix``.
    dof_groups : dict of str to tuple of str
        Named groups of DOF names beyond the rigid ones (``"strain"``).
    """

    name: ClassVar[str]
    n_dofs: ClassVar[int]
    dof_names: ClassVar[tuple[str, ...]]
    dof_groups: ClassVar[dict[str, tuple[str, ...]]]

    def point_map(self, r: FloatArray) -> FloatArray:
        """``B(r)``, (k, 3, n_dofs): displacement at offsets r (k, 3), m, per unit DOF."""
        ...

    def stiffness(self, volumes: FloatArray) -> FloatArray:
        """Internal stiffness (k, n_dofs, n_dofs) of blocks of volumes (k,), m³."""
        ...

    def load_vector(self, forces: FloatArray, dyads: FloatArray) -> FloatArray:
        """Generalised loads (k, n_dofs) from forces and moments (k, 6) and dyads (k, 3, 3)."""
        ...

    def mass(self, mass: FloatArray, inertia: FloatArray, volumes: FloatArray) -> FloatArray:
        """Lumped mass (k, n_dofs): block masses (k,), rotational inertia (k, 3), volumes (k,)."""
        ...


_REGISTRY: dict[str, type] = {}


def register_kind(cls: type) -> type:
    """Register a block kind class under its ``name`` (usable as a decorator).

    A registered kind can be given to :meth:`ffdem.Model.set_kind`; the
    drivers need no change for it (docs/architecture.md, "Where to add").

    Raises
    ------
    InputError
        The class lacks the protocol's attributes, its first six DOFs are not
        :data:`RIGID_DOFS`, or the name is taken by another class.
    """
    for attr in ("name", "n_dofs", "dof_names", "point_map", "stiffness", "load_vector"):
        if not hasattr(cls, attr):
            raise InputError(f"block kind {cls.__name__} lacks {attr!r}")
    names = tuple(cls.dof_names)  # type: ignore[attr-defined]
    if len(names) != cls.n_dofs or names[:6] != RIGID_DOFS:  # type: ignore[attr-defined]
        raise InputError(
            f"block kind {cls.__name__}: dof_names must have n_dofs entries starting with "
            f"{RIGID_DOFS}, got {names}"
        )
    old = _REGISTRY.get(cls.name)  # type: ignore[attr-defined]
    if old is not None and old.__qualname__ != cls.__qualname__:
        raise InputError(f"block kind name {cls.name!r} is taken by {old.__name__}")  # type: ignore[attr-defined]
    _REGISTRY[cls.name] = cls  # type: ignore[attr-defined]
    return cls


def registered_kinds() -> dict[str, type]:
    """The registered kind classes by name (a copy)."""
    return dict(_REGISTRY)


def check_kind(kind: Any) -> BlockKind:
    """``kind`` if it is an instance of a registered block kind, else an InputError."""
    cls = type(kind)
    if _REGISTRY.get(getattr(cls, "name", None)) is not cls:  # type: ignore[arg-type]
        raise InputError(
            f"kind must be an instance of a registered block kind "
            f"({', '.join(sorted(_REGISTRY))}), got {kind!r}"
        )
    return kind


def rigid_point_map(r: FloatArray) -> FloatArray:
    """``[I, −[r]×]``, (k, 3, 6): the rigid-body part of every kind's point map."""
    k = len(r)
    B = np.zeros((k, 3, 6))
    B[:, [0, 1, 2], [0, 1, 2]] = 1.0
    # −[r]× θ = θ × r: columns of the rotations
    B[:, 0, 4], B[:, 0, 5] = r[:, 2], -r[:, 1]
    B[:, 1, 3], B[:, 1, 5] = -r[:, 2], r[:, 0]
    B[:, 2, 3], B[:, 2, 4] = r[:, 1], -r[:, 0]
    return B


__all__ = [
    "RIGID_DOFS",
    "BlockKind",
    "check_kind",
    "register_kind",
    "registered_kinds",
    "rigid_point_map",
]

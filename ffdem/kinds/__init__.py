"""Block kinds: how a block moves and what its own DOFs cost (docs/architecture.md).

``Rigid`` (6 DOFs) and ``ConstantStrain(E, nu)`` (12 DOFs) are the registered
kinds; a new kind is one module with a class that follows :class:`BlockKind`
and one :func:`register_kind` line. :class:`DofLayout` gives a model one block
size for all its blocks and the kinematics and stiffness kernels for it.
"""

from .base import RIGID_DOFS, BlockKind, check_kind, register_kind, registered_kinds
from .constant_strain import STRAIN_NAMES, ConstantStrain
from .layout import DofLayout
from .rigid import Rigid

__all__ = [
    "RIGID_DOFS",
    "STRAIN_NAMES",
    "BlockKind",
    "ConstantStrain",
    "DofLayout",
    "Rigid",
    "check_kind",
    "register_kind",
    "registered_kinds",
]

"""Joint laws of the face springs (stiffness per unit area, Pa/m)."""

from .joint_laws import Elastic, JointLaw, MohrCoulomb, NoTension

__all__ = ["Elastic", "JointLaw", "MohrCoulomb", "NoTension"]

"""Assembly: kinematics, contact stiffness, the global pattern, forces and stress."""

from .kinematics import (
    elastic_tractions,
    face_frame_D,
    gather_point_forces,
    internal_force,
    point_B,
    relative_displacement,
)
from .pattern import StiffnessPattern, stiffness_pattern
from .stiffness import assemble, contact_stiffness, contact_stiffness_points
from .stress import block_stress, contact_mean_tractions, face_traction_stress

__all__ = [
    "StiffnessPattern",
    "assemble",
    "block_stress",
    "contact_mean_tractions",
    "contact_stiffness",
    "contact_stiffness_points",
    "elastic_tractions",
    "face_frame_D",
    "face_traction_stress",
    "gather_point_forces",
    "internal_force",
    "point_B",
    "relative_displacement",
    "stiffness_pattern",
]

"""Geometry: immutable block systems, their contact and boundary faces."""

from .blocksystem import BlockSystem, Boundary, Contacts
from .cutting import JointSet, cut_blocks
from .faces import FaceSet, build_faces
from .grid import box_grid
from .meshio_import import from_meshio
from .polyhedra import from_polyhedra

__all__ = [
    "BlockSystem",
    "Boundary",
    "Contacts",
    "FaceSet",
    "JointSet",
    "box_grid",
    "build_faces",
    "cut_blocks",
    "from_meshio",
    "from_polyhedra",
]

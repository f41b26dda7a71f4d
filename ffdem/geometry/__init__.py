"""Geometry: immutable block systems, their contact and boundary faces."""

from .blocksystem import BlockSystem, Boundary, Contacts
from .faces import FaceSet, build_faces
from .grid import box_grid
from .meshio_import import from_meshio
from .polyhedra import from_polyhedra

__all__ = [
    "BlockSystem",
    "Boundary",
    "Contacts",
    "FaceSet",
    "box_grid",
    "build_faces",
    "from_meshio",
    "from_polyhedra",
]

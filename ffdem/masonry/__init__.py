"""Generators of masonry block systems: arches and walls."""

from .arches import arch
from .walls import wall

__all__ = ["arch", "wall"]

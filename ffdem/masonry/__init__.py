"""Generators of masonry block systems."""

from .walls import wall

__all__ = ["wall"]

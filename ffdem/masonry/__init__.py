"""Generators of masonry block systems."""

from .arches import arch

__all__ = ["arch"]

"""Boundary conditions, one module each: reflective box walls (seed Eq. 7-8)."""

from sphlab.boundaries.walls import reflect_walls

__all__ = ["reflect_walls"]

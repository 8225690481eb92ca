"""Boundary conditions, one module each: reflective box walls (seed Eq. 7-8) and the
circular domain."""

from sphlab.boundaries.circle import reflect_circle
from sphlab.boundaries.walls import reflect_walls

__all__ = ["reflect_circle", "reflect_walls"]

"""Shared helpers of the scenarios: square lattices and the initial-state record."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphlab.particles import Particles


@dataclass(frozen=True)
class InitialState:
    """What a scenario hands to the simulation.

    particles: positions, velocities, rho0, fluid, fixed (masses are set by the mass rule);
    spacing: initial lattice spacing (m), the unit of ``particles.h_factor``;
    fluid_area: initial area (m2) of each fluid, for the seed mass m = rho0 A / N.
    """

    particles: Particles
    spacing: float
    fluid_area: tuple[float, ...]
    fixed_mass_factor: float = 1.0  # mass of a fixed particle relative to a fluid one


def lattice_spacing(width: float, height: float, n_particles: int | None,
                    spacing: float | None) -> float:
    """The spacing of :func:`rectangle_lattice` (m), without the lattice: s = spacing, or
    sqrt(width height / n) when spacing is None, then fitted to the columns,
    s = width / max(1, round(width / s))."""
    if spacing is None:
        spacing = math.sqrt(width * height / n_particles)
    return width / max(1, round(width / spacing))


def lattice_shape(width: float, height: float, s: float) -> tuple[int, int]:
    """(columns, rows) of :func:`rectangle_lattice` at spacing ``s``:
    n_x = max(1, round(width / s)), n_y = max(1, round(height / s))."""
    return max(1, round(width / s)), max(1, round(height / s))


def rectangle_lattice(x0: float, y0: float, width: float, height: float,
                      n_particles: int | None, spacing: float | None):
    """Cell-centred square lattice filling a rectangle.

    With ``spacing`` None, the spacing is chosen so that about ``n_particles`` fill the
    rectangle: s = sqrt(width height / n). The columns are fitted exactly, n_x =
    max(1, round(width / s)) and s = width / n_x; rows n_y = max(1, round(height / s)).
    Returns (x, y, s) with points at (x0 + (i + 1/2) s, y0 + (j + 1/2) s).
    """
    s = lattice_spacing(width, height, n_particles, spacing)
    nx, ny = lattice_shape(width, height, s)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x = x0 + (i.reshape(-1) + 0.5) * s
    y = y0 + (j.reshape(-1) + 0.5) * s
    return x, y, s

"""Helpers the tests share: thin conveniences around sphlab kernels (not oracles; the
independent reference is tests/reference.py)."""

import numpy as np

from sphlab.boundaries.obstacles import count_inside_moving
from sphlab.particles import VARIABLES, Particles
from sphlab.physics import pair_forces, particle_factors


def compute_forces(x, y, u, v, mass, rho, rho0, fixed, h, kappa, mu, gx, gy, offsets, ids,
                   fx, fy):
    """Seed Eq. 3-4 (:func:`pair_forces`) from masses and densities: writes fx, fy (N,).
    (The run loop calls :func:`particle_factors` (which it also uses for the density
    check) and :func:`pair_forces` itself, with buffers it keeps.)"""
    vol = np.empty(x.shape[0])
    dev = np.empty(x.shape[0])
    particle_factors(mass, rho, rho0, np.inf, vol, dev)
    pair_forces(x, y, u, v, vol, dev, rho, fixed, h, kappa, mu, gx, gy, offsets, ids, fx, fy)


def count_inside(x, y, discs, verts, offsets):
    """Number of particles inside some obstacle."""
    return count_inside_moving(x, y, np.zeros(x.shape[0], dtype=np.bool_), discs, verts,
                               offsets)


def particles_from_structured(arr: np.ndarray) -> Particles:
    """The inverse of Particles.as_structured."""
    return Particles(**{name: np.ascontiguousarray(arr[name]) for name in VARIABLES})

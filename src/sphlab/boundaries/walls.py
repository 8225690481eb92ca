"""Reflective box walls (seed Eq. 7-8), applied immediately after each position update.

For each component d, a particle that crossed the wall at b is mirrored back and its
normal velocity reversed and damped:

    x_d <- 2 b - x_d,    v_d <- -beta v_d        (only the normal component changes)

A particle that moved more than one box width in a step is still outside afterwards;
:mod:`sphlab.simulation` reports that as an instability.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


# Inlined at numba level into the kernels that call it (as a called function it made
# the one-pass advance 2x slower). numba's cache does not see edits here from callers
# in other modules: clear the __pycache__ directories after changing it.
@njit(cache=True, inline="always")
def reflect_1d(x, u, lo, hi, beta):
    """Seed Eq. 7-8 for one component of one particle: (x_d, v_d) after the walls lo, hi."""
    if x < lo:
        return 2.0 * lo - x, -beta * u
    if x > hi:
        return 2.0 * hi - x, -beta * u
    return x, u


@njit(parallel=True, cache=True)
def reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta, open_left,
                        open_right):
    """Seed Eq. 7-8 with the left and/or right side open (no reflection there)."""
    lo = -np.inf if open_left else xmin
    hi = np.inf if open_right else xmax
    for k in prange(x.shape[0]):
        if fixed[k]:
            continue
        x[k], u[k] = reflect_1d(x[k], u[k], lo, hi, beta)
        y[k], v[k] = reflect_1d(y[k], v[k], ymin, ymax, beta)


def reflect_walls(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta):
    """Seed Eq. 7-8 on every moving particle, in place, all four walls closed."""
    reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta, False, False)

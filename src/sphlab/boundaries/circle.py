"""Circular domain of radius R_max centred at (0, 0), applied after each position update.

Crossing test: ||x|| > R_max. Reflection (the radial distance is mirrored across the
circle, the normal velocity reversed and damped, the tangential velocity kept):

    n = x / ||x||,   x <- x (2 R_max / ||x|| - 1),   v <- v - (1 + beta) (v . n) n

The hashing uses the bounding square [-R_max, R_max]^2 (seed Eq. 1 with that box); bins
entirely outside the disc never hold a particle, so they cost no neighbour search.
"""

from __future__ import annotations

import math

from numba import njit, prange


@njit(cache=True)
def _reflect_circle(x, y, u, v, r_max, beta):
    r = math.sqrt(x * x + y * y)
    if not r > r_max:
        return x, y, u, v
    nx = x / r
    ny = y / r
    scale = 2.0 * r_max / r - 1.0
    vn = u * nx + v * ny
    return x * scale, y * scale, u - (1.0 + beta) * vn * nx, v - (1.0 + beta) * vn * ny


@njit(parallel=True, cache=True)
def reflect_circle(x, y, u, v, fixed, r_max, beta):
    """Reflect every moving particle that left the disc ||x|| <= r_max, in place."""
    for k in prange(x.shape[0]):
        if fixed[k]:
            continue
        x[k], y[k], u[k], v[k] = _reflect_circle(x[k], y[k], u[k], v[k], r_max, beta)


@njit(parallel=True, cache=True)
def count_outside(x, y, r_max):
    """Number of particles with ||x|| > r_max (after the reflection: an instability)."""
    n = 0
    r2 = r_max * r_max
    for k in prange(x.shape[0]):
        if x[k] * x[k] + y[k] * y[k] > r2:
            n += 1
    return n

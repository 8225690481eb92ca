"""Open boundaries: outflow that removes particles, and the inflow buffer zone.

Outflow: a particle is removed when it is more than h beyond an open side of the box and
still moving away from it (x > xmax + h with u > 0, or x < xmin - h with u < 0); its slot
is freed (positions and velocities become NaN in the run record, ``active`` = 0).

Buffer zones (:func:`apply_buffers`, for a channel): the particles before ``x_in`` move
with the prescribed inflow velocity, and beyond ``x_out`` the SPH force is off (the tunnel
uses an inlet zone of 3 h and no outlet zone, x_out = inf). Sources that seed particles
are in :mod:`sphlab.boundaries.sources`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True)
def remove_outflow(x, y, u, v, active, fixed, xmin, xmax, h, open_left, open_right, mass):
    """Free the slots of particles more than h beyond an open side and moving away.

    Returns the removed mass (kg m-1). Removed particles get NaN positions/velocities.
    Serial, so the removed mass (a running sum) is the same for any number of threads.
    """
    removed = 0.0
    for k in range(x.shape[0]):
        if not active[k] or fixed[k]:
            continue
        gone = (open_right and x[k] > xmax + h and u[k] > 0.0) or (
            open_left and x[k] < xmin - h and u[k] < 0.0)
        if gone:
            removed += mass[k]
            active[k] = 0
            x[k] = np.nan
            y[k] = np.nan
            u[k] = np.nan
            v[k] = np.nan
    return removed


@njit(parallel=True, cache=True)
def apply_buffers(x, y, u, v, fx, fy, rho, fixed, x_in, u_in, v_in, x_out):
    """Inflow and outflow buffer zones of an open channel, applied before the time step.

    Inflow (x < x_in): the velocity is prescribed, v = (u_in, v_in), and the force zeroed,
    so the zone moves as a piston and feeds the channel at the inflow speed. Outflow
    (x > x_out): the force is zeroed, so particles coast out at the velocity they had
    (no tension from the missing fluid downstream pulls them back).
    """
    for k in prange(x.shape[0]):
        if fixed[k]:
            continue
        if x[k] < x_in:
            u[k] = u_in
            v[k] = v_in
            fx[k] = 0.0
            fy[k] = 0.0
        elif x[k] > x_out:
            fx[k] = 0.0
            fy[k] = 0.0

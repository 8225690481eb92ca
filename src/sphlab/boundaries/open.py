"""Open boundaries: sources that seed particles and outflow that removes them.

Source: a straight nozzle (segment) that emits rows of particles with a fixed velocity.
Rows are ``spacing`` apart across the nozzle and emitted each time the previous row has
travelled ``row_gap`` along the jet, so the emitted rate is

    rate = (nozzle width / spacing) x |v| / row_gap   particles per second.

A configured rate sets ``row_gap``; a rate whose rows would be closer than half a spacing
(the particles would overlap) cannot be met and is a config error. Emission uses free
slots of the source's fluid; when none is free (the cap on N), the row is skipped and
counted (``n_skipped``).

Outflow: a particle is removed when it is more than h beyond an open side of the box and
still moving away from it (x > xmax + h with u > 0, or x < xmin - h with u < 0); its slot
is freed (positions and velocities become NaN in the run record, ``active`` = 0).

Buffer zones (:func:`apply_buffers`, for a channel): the first ``3 h`` after the inlet
move with the prescribed inflow velocity, and in the last ``3 h`` before the outlet the
SPH force is off, so neither open end is a free surface that pulls the flow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange


@dataclass
class Source:
    """A nozzle from (x0, y0) to (x1, y1) emitting fluid ``fluid`` at velocity (u, v)."""

    x0: float
    y0: float
    x1: float
    y1: float
    u: float
    v: float
    fluid: int
    spacing: float
    row_gap: float
    travelled: float = 0.0
    n_emitted: int = 0
    n_skipped: int = 0
    mass_emitted: float = 0.0
    _row: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        width = math.hypot(self.x1 - self.x0, self.y1 - self.y0)
        n = max(1, round(width / self.spacing))
        s = (np.arange(n) + 0.5) / n
        self._row = np.c_[self.x0 + s * (self.x1 - self.x0), self.y0 + s * (self.y1 - self.y0)]

    @property
    def speed(self) -> float:
        return math.hypot(self.u, self.v)

    def rows_due(self, dt: float) -> list[float]:
        """Advance by dt; the distances (from the nozzle) of the rows to emit now."""
        self.travelled += self.speed * dt
        out = []
        while self.travelled >= self.row_gap:
            self.travelled -= self.row_gap
            out.append(self.travelled)
        return out


def emit(source: Source, p, dt: float, mass_of_fluid: np.ndarray, rho0_of_fluid: np.ndarray
         ) -> int:
    """Emit the rows due in this step into free slots of the source's fluid (in place)."""
    rows = source.rows_due(dt)
    if not rows:
        return 0
    direction = np.array([source.u, source.v]) / source.speed
    emitted = 0
    for dist in rows:
        free = np.flatnonzero((p.active == 0) & (p.fluid == source.fluid))
        pts = source._row + dist * direction
        if free.size < len(pts):
            source.n_skipped += len(pts)
            continue
        slots = free[: len(pts)]
        p.x[slots], p.y[slots] = pts[:, 0], pts[:, 1]
        p.u[slots], p.v[slots] = source.u, source.v
        p.mass[slots] = mass_of_fluid[source.fluid]
        p.rho0[slots] = rho0_of_fluid[source.fluid]
        p.fixed[slots] = False
        p.active[slots] = 1
        emitted += len(pts)
        source.mass_emitted += float(mass_of_fluid[source.fluid]) * len(pts)
    source.n_emitted += emitted
    return emitted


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

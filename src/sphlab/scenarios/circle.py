"""Sloshing in a circular domain of radius R_max centred at (0, 0).

The lower part of the disc is filled with fluid up to a tilted free surface
y = fill_level + tan(tilt) x, at rest; released under gravity, the fluid sloshes inside
the circular wall (the circle's reflection rule: radial distance mirrored, normal
velocity reversed and damped by beta). The box of the config is ignored: the hashing box
is the bounding square [-R_max, R_max]^2. Runtime: 2,500 particles for 2 s take seconds.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from sphlab.particles import Particles
from sphlab.scenarios._lattice import (
    InitialState,
    chord_bounds,
    columns_within,
    count_in_rows,
    row_points,
)
from sphlab.scenarios.base import Scenario
from sphlab.spec import ConfigError, spec


@dataclass(frozen=True, kw_only=True)
class Params:
    """The ``circle`` section of a config."""

    r_max: float = spec(0.5, help="radius R_max of the circular domain (m)", gt=0)
    fill_level: float = spec(
        -0.1, help="height of the free surface at x = 0 (m), between -R_max and R_max"
    )
    tilt: float = spec(
        20.0, help="initial tilt of the free surface (degrees)", gt=-60, lt=60,
        units="degree"
    )


@functools.lru_cache(maxsize=64)
def _fluid_area(r: float, fill_level: float, tilt: float) -> float:
    """The area (m2) of the disc of radius r below the tilted level, sampled on an
    801 x 801 grid (kept for the plan's several asks of the same config)."""
    slope = math.tan(math.radians(tilt))
    fine = np.linspace(-r, r, 801)
    fx, fy = np.meshgrid(fine, fine)
    inside = (fx**2 + fy**2 < r * r) & (fy < fill_level + slope * fx)
    return float(inside.mean() * (2 * r) ** 2)


def _row_bounds(g: np.ndarray, r: float, s: float, fill_level: float, slope: float):
    """For each row y = g[j] of the circle's lattice, the columns [lo, hi) of g that can
    pass its test hypot(x, y) < r - s/2 and y < fill_level + slope x, and within them
    the columns [sure_lo, sure_hi) that pass it for certain.

    The disc's bounds are those of :func:`chord_bounds`. The level's are the rows below
    fill_level - |slope| r - m_y (all pass it) or above fill_level + |slope| r + m_y
    (none do), m_y = 2 s + 8 eps (|fill_level| + |slope| r + r), and in the others the
    columns beyond x = (y - fill_level) / slope by m_y / |slope| + 4 eps |x|: the test's
    rounding carried to x, with room to spare. A row of the level's band tests about
    4 / |slope| columns, and the band has about 2 |slope| r / s + 4 rows."""
    eps = float(np.finfo(float).eps)
    x_lo, x_hi, in_lo, in_hi = chord_bounds(g, r - s / 2, s)
    m_y = 2 * s + 8 * eps * (abs(fill_level) + abs(slope) * r + r)
    above = g > fill_level + abs(slope) * r + m_y
    x_lo[above], x_hi[above] = np.inf, -np.inf
    level_sure = g < fill_level - abs(slope) * r - m_y
    sure_lo = np.where(level_sure, in_lo, np.inf)
    sure_hi = np.where(level_sure, in_hi, -np.inf)
    if slope != 0:
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            level = (g - fill_level) / slope
            m_x = m_y / abs(slope) + 4 * eps * np.abs(level)
            near, far = level - m_x, level + m_x  # x = level, widened either way
        bounded = np.isfinite(near) & np.isfinite(far) & ~level_sure
        if slope > 0:  # the fluid lies at x > level
            x_lo = np.where(bounded, np.maximum(x_lo, near), x_lo)
            sure_lo = np.where(bounded, np.maximum(in_lo, far), sure_lo)
            sure_hi = np.where(bounded, in_hi, sure_hi)
        else:  # at x < level
            x_hi = np.where(bounded, np.minimum(x_hi, far), x_hi)
            sure_lo = np.where(bounded, in_lo, sure_lo)
            sure_hi = np.where(bounded, np.minimum(in_hi, near), sure_hi)
    return columns_within(g, x_lo, x_hi, sure_lo, sure_hi)


class Circle(Scenario):
    """Scenario ``circle`` (see the module docstring)."""

    name = "circle"
    Params = Params
    boundary = "circle"

    def check(self, cfg) -> None:
        p: Params = cfg.params
        path = self.name
        if not -p.r_max < p.fill_level < p.r_max:
            raise ConfigError(f"{path}.fill_level", p.fill_level,
                              f"a height between -r_max and r_max ({p.r_max})")

    def spacing(self, cfg) -> float:
        """sqrt(fluid area / N) (or particles.spacing), the area of the fluid region
        sampled on a fine grid."""
        if cfg.particles.spacing:
            return cfg.particles.spacing
        p: Params = cfg.params
        area = _fluid_area(p.r_max, p.fill_level, p.tilt)
        if area == 0:
            raise ConfigError("circle.fill_level", p.fill_level,
                              "a level leaving fluid on the 801 x 801 sample of the disc "
                              "that sets the spacing from particles.n_particles; for a "
                              "thinner fill give particles.spacing")
        return math.sqrt(area / cfg.particles.n_particles)

    def particle_count(self, cfg) -> int:
        """The lattice points :meth:`make_initial_state` keeps, counted with the same test
        on the few columns of each row near its bounds (:func:`_row_bounds`), the columns
        within counted untested: time and memory of the rows, not of the points."""
        g, lo, sure_lo, sure_hi, hi, passes = self._rows(cfg)
        return count_in_rows(g, lo, sure_lo, sure_hi, hi, passes)

    def make_initial_state(self, cfg) -> InitialState:
        p: Params = cfg.params
        s = self.spacing(cfg)
        kept = list(self._kept_rows(cfg))
        x = np.concatenate([bx for bx, _ in kept])
        y = np.concatenate([by for _, by in kept])
        if x.size == 0:
            raise ConfigError("circle.fill_level", p.fill_level, "a level that leaves some fluid")
        fluid = np.zeros(x.size, dtype=np.int32)
        particles = Particles.create(x, y, rho0=cfg.fluids[0].rho0, fluid=fluid)
        return InitialState(particles=particles, spacing=s, fluid_area=(x.size * s * s,))

    def _rows(self, cfg):
        """(g, lo, sure_lo, sure_hi, hi, passes): the lattice coordinates g = -r + s/2,
        ... < r, the bounds of each row (:func:`_row_bounds`) and the test of a point
        passes(x, y): strictly inside r - s/2 and below the level y < fill_level +
        tan(tilt) x."""
        p: Params = cfg.params
        r = p.r_max
        slope = math.tan(math.radians(p.tilt))
        s = self.spacing(cfg)
        g = np.arange(-r + s / 2, r, s)

        def passes(x, y):
            return (np.hypot(x, y) < r - s / 2) & (y < p.fill_level + slope * x)

        return (g, *_row_bounds(g, r, s, p.fill_level, slope), passes)

    def _kept_rows(self, cfg):
        """(x, y) of the kept points of the lattice g x g in row order, a block of rows at
        a time: only each row's candidate columns are tested (:func:`_row_bounds`), so
        time and memory are those of the kept points and a few columns a row, not of the
        square (a thin fill of a large disc)."""
        g, lo, _, _, hi, passes = self._rows(cfg)
        for x, y in row_points(g, lo, hi):
            keep = passes(x, y)
            yield x[keep], y[keep]

    def fluids_used(self, cfg) -> int:
        return 1

    def box(self, cfg) -> tuple[float, float, float, float]:
        """The hashing box: the bounding square of the disc."""
        r = cfg.params.r_max
        return (-r, r, -r, r)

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
from sphlab.scenarios._lattice import InitialState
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
        20.0, help="initial tilt of the free surface (degrees)", gt=-60, lt=60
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
        return math.sqrt(_fluid_area(p.r_max, p.fill_level, p.tilt) / cfg.particles.n_particles)

    def particle_count(self, cfg) -> int:
        """The lattice points :meth:`make_initial_state` keeps, counted block by block of
        rows with the same test (memory of a block, not of the state)."""
        return sum(x.size for x, _ in self._kept_rows(cfg))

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

    def _kept_rows(self, cfg):
        """(x, y) of the kept points of the square lattice g x g, g = -r + s/2, ... < r,
        a block of rows at a time, in row order: the points strictly inside r - s/2 and
        below the level y < fill_level + tan(tilt) x. The memory is that of a block of
        about 2**20 points and of the kept points, not of the whole square."""
        p: Params = cfg.params
        r = p.r_max
        slope = math.tan(math.radians(p.tilt))
        s = self.spacing(cfg)
        g = np.arange(-r + s / 2, r, s)
        rows = max(1, (1 << 20) // max(g.size, 1))
        for a in range(0, g.size, rows):
            gx, gy = np.meshgrid(g, g[a:a + rows])
            gx, gy = gx.ravel(), gy.ravel()
            keep = (np.hypot(gx, gy) < r - s / 2) & (gy < p.fill_level + slope * gx)
            yield gx[keep], gy[keep]

    def fluids_used(self, cfg) -> int:
        return 1

    def box(self, cfg) -> tuple[float, float, float, float]:
        """The hashing box: the bounding square of the disc."""
        r = cfg.params.r_max
        return (-r, r, -r, r)

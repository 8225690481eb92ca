"""Water tunnel: an open channel with steady inflow past a fixed cylinder.

The channel [xmin, xmax] x [ymin, ymax] starts full of fluid moving at the inflow speed U.
Floor and ceiling reflect (seed Eq. 7-8); the upstream and downstream sides are open: a
particle more than h beyond them and moving away is removed, and a source at x = xmin
seeds a new row of particles (spacing as the initial lattice) each time the last row has
moved one spacing, so the inflow is steady. N is capped by ``particles.max_particles``.
An inlet buffer zone of width 3 h (sphlab.boundaries.open.apply_buffers) moves at U, so
the inflow is a piston rather than a free surface; there is no outlet zone (the force
stays on up to the outflow, x_out = inf). The cylinder is made of tightly packed fixed particles (spacing ``fixed_spacing`` x the
fluid spacing) that take part in the density and forces of the others but never move; a
geometric disc obstacle of the same radius guarantees no fluid particle ends a step
inside it. Set gravity to 0 for a horizontal tunnel. Runtime: 2,500 particles for 2 s
take seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphlab.boundaries.sources import Source
from sphlab.config import ObstacleConfig
from sphlab.particles import Particles
from sphlab.scenarios._lattice import InitialState, lattice_spacing
from sphlab.scenarios.base import Scenario
from sphlab.spec import ConfigError, spec

BUFFER_WIDTH = 3.0  # width of the inlet buffer zone, in units of h


@dataclass(frozen=True, kw_only=True)
class Params:
    """The ``tunnel`` section of a config."""

    inflow_speed: float = spec(1.0, help="inflow speed U (m s-1), along +x", gt=0)
    cylinder_x: float = spec(0.5, help="cylinder centre x (m)")
    cylinder_y: float = spec(0.25, help="cylinder centre y (m)")
    cylinder_r: float = spec(0.06, help="cylinder radius (m)", gt=0)
    fixed_spacing: float = spec(0.5, help="spacing of the cylinder's fixed particles, as a "
                                 "fraction of the fluid spacing", gt=0.2, le=1,
                                 units="1")


class Tunnel(Scenario):
    """Scenario ``tunnel`` (see the module docstring)."""

    name = "tunnel"
    Params = Params
    open_sides = (True, True)

    def check(self, cfg) -> None:
        p: Params = cfg.params
        path = self.name
        d = cfg.domain
        r = p.cylinder_r
        if not (d.xmin + r < p.cylinder_x < d.xmax - r):
            raise ConfigError(f"{path}.cylinder_x", p.cylinder_x,
                              f"a centre keeping the cylinder inside ({d.xmin}, {d.xmax})")
        if not (d.ymin + r < p.cylinder_y < d.ymax - r):
            raise ConfigError(f"{path}.cylinder_y", p.cylinder_y,
                              f"a centre keeping the cylinder inside ({d.ymin}, {d.ymax})")

    def spacing(self, cfg) -> float:
        """sqrt(fluid area / N) (or particles.spacing), fitted to the tunnel's columns."""
        p: Params = cfg.params
        d = cfg.domain
        area = d.width * d.height - math.pi * p.cylinder_r**2
        return lattice_spacing(d.width, d.height, None,
                               cfg.particles.spacing or math.sqrt(area / cfg.particles.n_particles))

    def make_initial_state(self, cfg) -> InitialState:
        p: Params = cfg.params
        d = cfg.domain
        s = self.spacing(cfg)
        nx = max(1, round(d.width / s))
        ny = max(1, round(d.height / s))
        gx, gy = np.meshgrid(d.xmin + (np.arange(nx) + 0.5) * s, d.ymin + (np.arange(ny) + 0.5) * s)
        gx, gy = gx.ravel(), gy.ravel()
        outside = np.hypot(gx - p.cylinder_x, gy - p.cylinder_y) >= p.cylinder_r + 0.5 * s
        fx_, fy_ = gx[outside], gy[outside]
        sf = p.fixed_spacing * s
        c = np.arange(-p.cylinder_r + sf / 2, p.cylinder_r, sf)
        cx, cy = np.meshgrid(c, c)
        inside = np.hypot(cx, cy) <= p.cylinder_r - 0.5 * sf
        cx, cy = p.cylinder_x + cx[inside], p.cylinder_y + cy[inside]
        x = np.concatenate([fx_, cx])
        y = np.concatenate([fy_, cy])
        fixed = np.concatenate([np.zeros(fx_.size, bool), np.ones(cx.size, bool)])
        u = np.where(fixed, 0.0, p.inflow_speed)
        particles = Particles.create(x, y, u=u, rho0=cfg.fluids[0].rho0, fluid=0, fixed=fixed)
        # seed mass of fluid 0 from the fluid lattice; fixed particles pack (1/fixed_spacing)^2
        # tighter, so they get a fixed_spacing^2 share of that mass (same mass per area)
        return InitialState(particles=particles, spacing=s, fluid_area=(float(fx_.size * s * s),),
                            fixed_mass_factor=p.fixed_spacing**2)

    def fluids_used(self, cfg) -> int:
        return 1

    def obstacles(self, cfg) -> list[ObstacleConfig]:
        p = cfg.params
        return [ObstacleConfig(type="disc", x=p.cylinder_x, y=p.cylinder_y, r=p.cylinder_r)]

    def make_sources(self, cfg, spacing: float):
        d = cfg.domain
        u = cfg.params.inflow_speed
        return [Source(x0=d.xmin, y0=d.ymin, x1=d.xmin, y1=d.ymax, u=u, v=0.0, fluid=0,
                       spacing=spacing, row_gap=spacing, speed_key="tunnel.inflow_speed")]

    def buffers(self, cfg, h: float):
        """The inlet zone x < xmin + 3 h moves at (U, 0); no outlet zone (x_out = inf)."""
        d = cfg.domain
        return (d.xmin + BUFFER_WIDTH * h, cfg.params.inflow_speed, 0.0, math.inf)

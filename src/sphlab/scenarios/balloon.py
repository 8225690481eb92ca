"""Water balloon: a disc of fluid, optionally thrown, dropped into a pool.

A pool fills the bottom of the box to ``pool_depth``; a disc of radius ``r`` centred at
(x, y) above it starts with velocity (u, v) and falls in. With two fluids and
``balloon_fluid: 1`` it is a heavy (or light) balloon dropped into a pool of the other
fluid. Runtime: 2,500 particles for 1.5 s take seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphlab.config import ConfigError, _spec
from sphlab.particles import Particles
from sphlab.scenarios._lattice import InitialState, rectangle_lattice


@dataclass(frozen=True, kw_only=True)
class Params:
    """The ``balloon`` section of a config."""

    pool_depth: float = _spec(0.3, help="depth of the pool (m); 0 = no pool", ge=0)
    x: float = _spec(0.5, help="balloon centre x (m)")
    y: float = _spec(0.7, help="balloon centre y (m)")
    r: float = _spec(0.12, help="balloon radius (m)", gt=0)
    u: float = _spec(0.0, help="initial balloon velocity along x (m s-1)")
    v: float = _spec(0.0, help="initial balloon velocity along y (m s-1)")
    balloon_fluid: int = _spec(0, help="fluid id of the balloon (the pool is fluid 0)", ge=0)

    def _check_against(self, cfg, path: str) -> None:
        d = cfg.domain
        if self.x - self.r < d.xmin or self.x + self.r > d.xmax:
            raise ConfigError(f"{path}.x", self.x, f"a centre keeping the balloon (r = {self.r})"
                              f" inside [{d.xmin}, {d.xmax}]")
        if self.y + self.r > d.ymax:
            raise ConfigError(f"{path}.y", self.y, f"<= ymax - r = {d.ymax - self.r}")
        if self.y - self.r < d.ymin + self.pool_depth:
            raise ConfigError(f"{path}.y", self.y, "a balloon above the pool (y - r >= "
                              f"ymin + pool_depth = {d.ymin + self.pool_depth})")
        if self.pool_depth >= d.height:
            raise ConfigError(f"{path}.pool_depth", self.pool_depth, f"< the box height {d.height}")
        if self.balloon_fluid >= len(cfg.fluids):
            raise ConfigError(f"{path}.balloon_fluid", self.balloon_fluid,
                              f"an index into `fluids` (below {len(cfg.fluids)})")


def make_initial_state(cfg) -> InitialState:
    p: Params = cfg.params
    d = cfg.domain
    pool_area = p.pool_depth * d.width
    disc_area = math.pi * p.r**2
    s = cfg.particles.spacing or math.sqrt((pool_area + disc_area) / cfg.particles.n_particles)
    xs, ys, fluid, us, vs = [], [], [], [], []
    if p.pool_depth > 0:
        px, py, s = rectangle_lattice(d.xmin, d.ymin, d.width, p.pool_depth, None, s)
        xs.append(px)
        ys.append(py)
        fluid.append(np.zeros(px.size, dtype=np.int32))
        us.append(np.zeros(px.size))
        vs.append(np.zeros(px.size))
    g = np.arange(-p.r + s / 2, p.r, s)
    bx, by = np.meshgrid(g, g)
    inside = bx**2 + by**2 < p.r**2
    xs.append(p.x + bx[inside])
    ys.append(p.y + by[inside])
    fluid.append(np.full(int(inside.sum()), p.balloon_fluid, dtype=np.int32))
    us.append(np.full(int(inside.sum()), p.u))
    vs.append(np.full(int(inside.sum()), p.v))
    x, y, f = np.concatenate(xs), np.concatenate(ys), np.concatenate(fluid)
    rho0 = np.array([fl.rho0 for fl in cfg.fluids])[f]
    particles = Particles.create(x, y, u=np.concatenate(us), v=np.concatenate(vs), rho0=rho0,
                                 fluid=f)
    counts = np.bincount(f, minlength=len(cfg.fluids))
    return InitialState(particles=particles, spacing=s,
                        fluid_area=tuple(float(c * s * s) for c in counts))


def fluids_used(cfg) -> int:
    return max(1, cfg.params.balloon_fluid + 1)

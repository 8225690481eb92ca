"""Jet or fountain: a nozzle seeds particles at a given rate and velocity into a tank.

A closed box with an optional pool of fluid 0 at the bottom; a nozzle of width ``width``
centred at (x, y), pointing at ``angle`` degrees from +x, emits fluid ``jet_fluid`` at
``speed``, ``rate`` particles per second, until the cap ``particles.max_particles`` is
reached. The particle spacing (of the pool and of the emitted rows) follows from
``particles.spacing`` or, with ``n_particles``, from the pool. Runtime: seconds.

With ``buffer`` > 0 the nozzle is a pipe ``buffer`` h long: in the zone the nozzle
sweeps over that length along the jet, particles move at the jet's velocity (the force
on them is zeroed), so the rows leave it a row gap apart and at the set speed. Without
it (0, the default) emitted particles are free at once; where the fluid ahead slows
them (a fountain's crown, a jet into a pool), the next rows are emitted onto them, and
the overlap's pressure throws particles off faster than the jet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphlab.boundaries.sources import Source
from sphlab.particles import Particles
from sphlab.scenarios._lattice import (
    InitialState,
    lattice_shape,
    lattice_spacing,
    rectangle_lattice,
)
from sphlab.scenarios.base import Scenario
from sphlab.spec import ConfigError, spec


@dataclass(frozen=True, kw_only=True)
class Params:
    """The ``jet`` section of a config."""

    pool_depth: float = spec(0.2, help="depth of the pool of fluid 0 (m); 0 = empty tank", ge=0)
    x: float = spec(0.2, help="nozzle centre x (m)")
    y: float = spec(0.5, help="nozzle centre y (m)")
    width: float = spec(0.06, help="nozzle width (m)", gt=0)
    angle: float = spec(-30.0, help="jet direction (degrees from +x; 90 = up: a fountain)",
                        units="degree")
    speed: float = spec(2.0, help="jet speed (m s-1)", gt=0)
    rate: float = spec(4000.0, help="emission rate (particles per second)", gt=0, units="s-1")
    jet_fluid: int = spec(0, help="fluid id of the jet", ge=0)
    buffer: float = spec(0.0, help="length of the nozzle's buffer zone along the jet, in "
                         "units of h: particles in it move at the jet's velocity (0: none)",
                         ge=0, units="1")


def _spacing(cfg) -> float:
    p, d = cfg.params, cfg.domain
    if cfg.particles.spacing:
        return cfg.particles.spacing
    area = p.pool_depth * d.width if p.pool_depth > 0 else p.width**2
    return math.sqrt(area / cfg.particles.n_particles)


def per_row(p, spacing: float) -> int:
    """Particles in one emitted row: the nozzle's width at the spacing (at least one)."""
    return max(1, round(p.width / spacing))


def row_gap(cfg, spacing: float) -> float:
    """Distance between emitted rows along the jet for the configured rate."""
    p = cfg.params
    return p.speed * per_row(p, spacing) / p.rate


def nozzle_ends(p) -> tuple[tuple[float, float], tuple[float, float]]:
    """The two ends (x, y) of the nozzle segment: its centre -/+ half its width across the
    jet's direction."""
    ang = math.radians(p.angle)
    tx, ty = -math.sin(ang), math.cos(ang)  # across the nozzle
    half = 0.5 * p.width
    return (p.x - half * tx, p.y - half * ty), (p.x + half * tx, p.y + half * ty)


class Jet(Scenario):
    """Scenario ``jet`` (see the module docstring)."""

    name = "jet"
    Params = Params

    def check(self, cfg) -> None:
        p: Params = cfg.params
        path = self.name
        d = cfg.domain
        if not (d.xmin < p.x < d.xmax and d.ymin + p.pool_depth < p.y < d.ymax):
            raise ConfigError(f"{path}.y" if d.xmin < p.x < d.xmax else f"{path}.x",
                              p.y if d.xmin < p.x < d.xmax else p.x,
                              "a nozzle inside the box and above the pool")
        outside = [(ex, ey) for ex, ey in nozzle_ends(p)
                   if not (d.xmin < ex < d.xmax and d.ymin < ey < d.ymax)]
        if outside:
            ex, ey = outside[0]
            raise ConfigError(f"{path}.width", p.width,
                              f"a nozzle whose ends lie inside the box [{d.xmin:g}, "
                              f"{d.xmax:g}] x [{d.ymin:g}, {d.ymax:g}]: centred at "
                              f"({p.x:g}, {p.y:g}) m at {p.angle:g} degrees, an end is at "
                              f"({ex:.4g}, {ey:.4g}) m (move {path}.x/{path}.y or narrow it)")
        if p.jet_fluid >= len(cfg.fluids):
            raise ConfigError(f"{path}.jet_fluid", p.jet_fluid,
                              f"an index into `fluids` (below {len(cfg.fluids)})")
        if cfg.particles.max_particles is None:
            raise ConfigError("particles.max_particles", None,
                              "a cap on the number of particles for a jet")
        s = self.spacing(cfg)
        gap = row_gap(cfg, s)
        if gap < 0.5 * s:
            raise ConfigError("jet.rate", p.rate,
                              f"at most {p.speed * per_row(p, s) / (0.5 * s):.4g} particles/s: "
                              f"at this speed and width the rows would be closer than half a spacing "
                              f"({gap:.3g} m < {0.5 * s:.3g} m)")
        if p.buffer > 0:
            self._check_buffer(cfg)

    def notes(self, cfg) -> tuple[str, ...]:
        """A rate whose rows are more than 10 % closer than the lattice spacing: the jet
        leaves the nozzle compressed, and its pressure speeds it past jet.speed
        (docs/jet_nozzle.md has the measurements)."""
        p = cfg.params
        s = self.spacing(cfg)
        gap = row_gap(cfg, s)
        ratio = s / gap  # emitted density over the lattice's: rows spacing apart across
        if ratio <= 1.1:
            return ()
        rest = p.speed * per_row(p, s) / s
        return (f"jet.rate {p.rate:g}: rows leave the nozzle {gap:.3g} m apart, the lattice "
                f"spacing being {s:.3g} m, so the jet starts compressed to {ratio:.2f} x the "
                f"lattice's density and its pressure speeds it past jet.speed = {p.speed:g} "
                f"m/s; at most {1.1 * rest:.4g} particles/s ({rest:.4g} at the lattice's "
                "density) leave at the set speed",)

    def _check_buffer(self, cfg) -> None:
        """The buffer zone's far corners inside the box (a zone that reached a wall
        would press its particles into it at the jet's velocity). Its near corners are
        the nozzle's ends, which :meth:`check` has found inside, and the box is convex."""
        p, d = cfg.params, cfg.domain
        (src,) = self.make_sources(cfg, self.spacing(cfg))
        length = src.buffer
        ex, ey = src.u / src.speed, src.v / src.speed
        for cx, cy in ((src.x0, src.y0), (src.x1, src.y1)):
            fx, fy = cx + length * ex, cy + length * ey
            if not (d.xmin < fx < d.xmax and d.ymin < fy < d.ymax):
                raise ConfigError("jet.buffer", p.buffer,
                                  f"a buffer zone inside the box: {p.buffer:g} h = "
                                  f"{length:.4g} m along the jet reaches ({fx:.4g}, "
                                  f"{fy:.4g}) m, outside the box [{d.xmin:g}, {d.xmax:g}] "
                                  f"x [{d.ymin:g}, {d.ymax:g}]")

    def spacing(self, cfg) -> float:
        """The pool's lattice spacing, or the jet's (no pool)."""
        p, d = cfg.params, cfg.domain
        s = _spacing(cfg)
        return lattice_spacing(d.width, p.pool_depth, None, s) if p.pool_depth > 0 else s

    def particle_count(self, cfg) -> int:
        """The pool's lattice (none without a pool)."""
        p, d = cfg.params, cfg.domain
        if p.pool_depth <= 0:
            return 0
        nx, ny = lattice_shape(d.width, p.pool_depth, self.spacing(cfg))
        return nx * ny

    def make_initial_state(self, cfg) -> InitialState:
        p, d = cfg.params, cfg.domain
        s = self.spacing(cfg)
        xs, ys = np.zeros(0), np.zeros(0)
        if p.pool_depth > 0:
            xs, ys, s = rectangle_lattice(d.xmin, d.ymin, d.width, p.pool_depth, None, s)
        particles = Particles.create(xs, ys, rho0=cfg.fluids[0].rho0, fluid=0)
        return InitialState(particles=particles, spacing=s, fluid_area=(float(xs.size * s * s),)
                            + tuple(0.0 for _ in cfg.fluids[1:]))

    def fluids_used(self, cfg) -> int:
        return max(1, cfg.params.jet_fluid + 1)

    def make_sources(self, cfg, spacing: float):
        p = cfg.params
        ang = math.radians(p.angle)
        (x0, y0), (x1, y1) = nozzle_ends(p)
        return [Source(x0=x0, y0=y0, x1=x1, y1=y1,
                       u=p.speed * math.cos(ang), v=p.speed * math.sin(ang),
                       fluid=p.jet_fluid, spacing=spacing, row_gap=row_gap(cfg, spacing),
                       speed_key="jet.speed",
                       buffer=p.buffer * cfg.particles.smoothing_length(spacing))]

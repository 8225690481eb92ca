"""Dam break: a rectangular column of fluid at rest in the lower-left corner of the box,
released under gravity at t = 0.

Shows the collapse of the column, the surge along the floor, the splash at the far wall
and the sloshing that follows. Reference: Martin & Moyce (1952), Phil. Trans. R. Soc. A
244:312-324 (the column of width a and height 2a is the validation case of the study).
Runtime: the default (2,500 particles, 1 s) takes a few seconds after compilation.

Layouts for two fluids (``fluids`` must list two): ``top_bottom`` puts fluid 1 in the
upper half of the column (heavy over light when fluid 1 is the denser),
``side_by_side`` puts fluid 1 in the right half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """The ``dam_break`` section of a config."""

    width: float = spec(0.5, help="column width a (m), from the left wall", gt=0)
    height: float = spec(0.8, help="column height (m), from the floor", gt=0)
    layout: str = spec(
        "single",
        help="fluid layout: 'single' (all fluid 0), 'top_bottom' (fluid 1 on top), "
        "'side_by_side' (fluid 1 on the right)",
        choices=("single", "top_bottom", "side_by_side"),
    )


class DamBreak(Scenario):
    """Scenario ``dam_break`` (see the module docstring)."""

    name = "dam_break"
    Params = Params

    def check(self, cfg) -> None:
        p: Params = cfg.params
        path = self.name
        d = cfg.domain
        if p.width > d.width:
            raise ConfigError(f"{path}.width", p.width, f"<= the box width {d.width}")
        if p.height > d.height:
            raise ConfigError(f"{path}.height", p.height, f"<= the box height {d.height}")
        if p.layout != "single" and len(cfg.fluids) < 2:
            raise ConfigError(
                f"{path}.layout", p.layout, "'single' unless `fluids` lists two fluids"
            )

    def spacing(self, cfg) -> float:
        p: Params = cfg.params
        return lattice_spacing(p.width, p.height, cfg.particles.n_particles,
                               cfg.particles.spacing)

    def particle_count(self, cfg) -> int:
        nx, ny = lattice_shape(cfg.params.width, cfg.params.height, self.spacing(cfg))
        return nx * ny

    def make_initial_state(self, cfg) -> InitialState:
        """The column on a cell-centred square lattice, at rest."""
        p: Params = cfg.params
        d = cfg.domain
        x, y, s = rectangle_lattice(
            d.xmin, d.ymin, p.width, p.height, cfg.particles.n_particles, cfg.particles.spacing
        )
        height = (np.max(y) - d.ymin) + 0.5 * s  # rows actually placed
        width = p.width
        fluid = np.zeros(x.size, dtype=np.int32)
        if p.layout == "top_bottom":
            fluid[y > d.ymin + 0.5 * height] = 1
        elif p.layout == "side_by_side":
            fluid[x > d.xmin + 0.5 * width] = 1
        rho0_of = np.array([f.rho0 for f in cfg.fluids])
        area = width * height
        counts = np.bincount(fluid, minlength=len(cfg.fluids))
        fluid_area = tuple(float(area * c / x.size) for c in counts)
        particles = Particles.create(x, y, rho0=rho0_of[fluid], fluid=fluid)
        return InitialState(particles=particles, spacing=s, fluid_area=fluid_area)

    def fluids_used(self, cfg) -> int:
        """How many of the config's fluids this scenario places (extra ones are an error)."""
        return 1 if cfg.params.layout == "single" else 2

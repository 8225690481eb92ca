"""Run configuration: the sections of a run config as frozen, keyword-only dataclasses.

A run is described by a YAML mapping (``config/scenarios/*.yaml``) with the sections
below plus the section of its scenario (``dam_break:``, ``jet:``, ...); every key has a
default, so ``{}`` is a valid config (the default dam break). :mod:`sphlab.load` reads
and validates a mapping into a :class:`SimConfig` (with the scenario's section as
``params``), raising :class:`~sphlab.spec.ConfigError` naming the key path, the value and
what was expected.

The numerical core never sees these objects: :mod:`sphlab.plan` resolves them into
scalars and arrays before the first step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import yaml

from sphlab import geometry
from sphlab.spec import ConfigError, describe_keys, spec, to_plain

#: config keys a run may change on resume: they cannot change its record
RESUMABLE_CHANGES = ("time.checkpoint_every",)

__all__ = ["ConfigError", "DomainConfig", "FluidConfig", "ForcingConfig", "ObstacleConfig",
           "ParticleConfig", "PhysicsConfig", "SimConfig", "StabilityConfig", "TimeConfig",
           "WallConfig", "describe_keys"]


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True, kw_only=True)
class DomainConfig:
    """The rectangular box [xmin, xmax] x [ymin, ymax] (m) with reflective walls."""

    xmin: float = spec(0.0, help="left wall (m)")
    xmax: float = spec(1.0, help="right wall (m)")
    ymin: float = spec(0.0, help="floor (m)")
    ymax: float = spec(1.0, help="ceiling (m)")

    def _check(self, path: str) -> None:
        if not self.xmax > self.xmin:
            raise ConfigError(f"{path}.xmax", self.xmax, f"a number > xmin = {self.xmin}")
        if not self.ymax > self.ymin:
            raise ConfigError(f"{path}.ymax", self.ymax, f"a number > ymin = {self.ymin}")
        for key, size in (("xmax", self.xmax - self.xmin), ("ymax", self.ymax - self.ymin)):
            if not math.isfinite(size * size):  # the area and squared distances must be finite
                raise ConfigError(f"{path}.{key}", getattr(self, key),
                                  "a box whose side (and its square) is a finite number")

    @property
    def width(self) -> float:
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        return self.ymax - self.ymin


@dataclass(frozen=True, kw_only=True)
class FluidConfig:
    """One fluid; its index in ``fluids`` is the particle's ``fluid`` id."""

    name: str = spec("water", help="label of the fluid")
    rho0: float = spec(1000.0, help="rest density rho0 (kg m-3; 2D, per unit depth)", gt=0)


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig:
    """Constants of the force law (seed Eq. 3-4) and the density formulation."""

    kappa: float = spec(100.0, help="bulk modulus kappa of p = kappa (rho - rho0) (m2 s-2)", gt=0)
    mu: float = spec(0.1, help="dynamic viscosity mu of the pairwise viscous term (Pa s)",
                     ge=0)
    gravity: tuple[float, float] = spec(
        (0.0, -9.81), help="external acceleration g_ext = (gx, gy) (m s-2)"
    )
    density: str = spec(
        "seed",
        help="density formulation: 'seed' (Eq. 2, sum of the neighbours' masses) or "
        "'number_density' (m_k times the kernel-weighted number density; Hu & Adams 2006: "
        "for fluids of different rest density)",
        choices=("seed", "number_density"),
    )

    def _check(self, path: str) -> None:
        g = math.hypot(*self.gravity)
        if not math.isfinite(g * g):
            raise ConfigError(f"{path}.gravity", list(self.gravity),
                              "an acceleration whose magnitude (and its square) is finite")


@dataclass(frozen=True, kw_only=True)
class WallConfig:
    """Reflective walls (seed Eq. 7-8)."""

    beta: float = spec(0.75, help="damping of the normal velocity at a wall bounce", ge=0, le=1,
                       units="1")


@dataclass(frozen=True, kw_only=True)
class ParticleConfig:
    """Resolution, smoothing length and mass rule."""

    n_particles: int | None = spec(
        2500, help="target number of fluid particles (sets the spacing); or give spacing", gt=0,
        lt=2**32, units="1")
    spacing: float | None = spec(
        None, help="initial lattice spacing (m); overrides n_particles when given", gt=0
    )
    h: float | None = spec(None, help="absolute smoothing length h (m); overrides h_factor", gt=0)
    h_factor: float = spec(
        1.3, help="h as a multiple of the initial particle spacing (used when h is null); "
        "> 1, or the initial lattice has no neighbours", gt=1, units="1"
    )
    max_particles: int | None = spec(
        None, help="cap on N for scenarios with sources (jet, tunnel); null = 1.5 x the "
        "initial count (tunnel) / required (jet)", gt=0, lt=2**32)
    mass: str = spec(
        "normalize",
        help="mass rule: 'normalize' (mean initial density of each fluid = rho0) or "
        "'seed' (m = rho0 A / N)",
        choices=("normalize", "seed"),
    )

    def _check(self, path: str) -> None:
        if self.n_particles is None and self.spacing is None:
            raise ConfigError(f"{path}.n_particles", None, "a particle count when spacing is null")

    def smoothing_length(self, spacing: float) -> float:
        """h: absolute, or h_factor times the initial spacing."""
        return self.h if self.h is not None else self.h_factor * spacing


@dataclass(frozen=True, kw_only=True)
class TimeConfig:
    """Time stepping (seed Eq. 5-6) and output schedule."""

    t_end: float = spec(1.0, help="simulated time (s); at least one time step dt", gt=0)
    dt: float | None = spec(
        None, help="time step (s); null = the CFL-type default of sphlab.integrate.default_dt", gt=0
    )
    cfl: float = spec(
        0.25, help="safety factor C of the default dt (used when dt is null)", gt=0, le=1,
        units="1"
    )
    save_every: int = spec(50, help="steps between saved frames (1 = every step)", ge=1,
                           lt=2**31, units="1")
    checkpoint_every: float | None = spec(
        None, help="wall-clock seconds between restart checkpoints (and one on SIGTERM) "
        "for `sphlab run --resume`; null = no checkpoints", gt=0)


@dataclass(frozen=True, kw_only=True)
class StabilityConfig:
    """When a run is declared unstable (the run record gets status = unstable)."""

    max_density_ratio: float = spec(
        3.0, help="unstable when some rho/rho0 exceeds this (particles collapsing)", gt=1,
        units="1"
    )
    max_energy_growth: float | None = spec(
        1.5,
        help="unstable when the total energy (kinetic + potential in g + internal) exceeds "
        "this factor times its initial value; null disables (use for forced or open flows)",
        gt=1, units="1",
    )
    energy_every: int = spec(
        10, help="steps between energy checks (the total energy costs a logarithm per "
        "particle); the other checks run every step", ge=1, lt=2**31, units="1"
    )


@dataclass(frozen=True, kw_only=True)
class ObstacleConfig:
    """A solid obstacle inside the box: a rectangle, a disc or a polygon (m).

    A particle that ends a step inside is reflected across the nearest surface with the
    wall rule (normal position mirrored, normal velocity times -beta, tangential kept).
    """

    type: str = spec("disc", help="'rectangle', 'disc' or 'polygon'",
                      choices=("rectangle", "disc", "polygon"))
    xmin: float | None = spec(None, help="rectangle: left edge (m)")
    xmax: float | None = spec(None, help="rectangle: right edge (m)")
    ymin: float | None = spec(None, help="rectangle: bottom edge (m)")
    ymax: float | None = spec(None, help="rectangle: top edge (m)")
    x: float | None = spec(None, help="disc: centre x (m)")
    y: float | None = spec(None, help="disc: centre y (m)")
    r: float | None = spec(None, help="disc: radius (m)", gt=0)
    points: tuple[tuple[float, float], ...] | None = spec(
        None, help="polygon: vertices [[x, y], ...] (m), at least 3, simple (no repeated "
        "vertex, no crossing or touching edges)")

    def _check(self, path: str) -> None:
        need = {"rectangle": ("xmin", "xmax", "ymin", "ymax"), "disc": ("x", "y", "r"),
                "polygon": ("points",)}[self.type]
        for key in need:
            if getattr(self, key) is None:
                raise ConfigError(f"{path}.{key}", None, f"a value for a {self.type} obstacle")
        others = {"xmin", "xmax", "ymin", "ymax", "x", "y", "r", "points"} - set(need)
        for key in sorted(others):
            if getattr(self, key) is not None:
                raise ConfigError(f"{path}.{key}", getattr(self, key),
                                  f"nothing: {key!r} is not a key of a {self.type} obstacle")
        if self.type == "rectangle":
            if not self.xmax > self.xmin:
                raise ConfigError(f"{path}.xmax", self.xmax, f"a number > xmin = {self.xmin}")
            if not self.ymax > self.ymin:
                raise ConfigError(f"{path}.ymax", self.ymax, f"a number > ymin = {self.ymin}")
        if self.type == "polygon":
            pts = self.points
            if len(pts) < 3:
                raise ConfigError(f"{path}.points", [list(p) for p in pts], "at least 3 vertices")
            if len(pts) > geometry.MAX_VERTICES:
                raise ConfigError(f"{path}.points", f"<{len(pts)} vertices>",
                                  f"at most {geometry.MAX_VERTICES} vertices")
            if abs(geometry.signed_area(pts)) < 1e-12:
                raise ConfigError(f"{path}.points", [list(p) for p in pts],
                                  "vertices enclosing a non-zero area")
            problem = geometry.polygon_defect(pts)
            if problem:
                raise ConfigError(f"{path}.points", [list(p) for p in pts],
                                  f"a simple polygon ({problem})")

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the obstacle (m)."""
        if self.type == "rectangle":
            return (self.xmin, self.xmax, self.ymin, self.ymax)
        if self.type == "disc":
            return (self.x - self.r, self.x + self.r, self.y - self.r, self.y + self.r)
        return geometry.bounds(self.points)

    def vertices(self) -> list[tuple[float, float]]:
        """The outline of a rectangle or polygon, counter-clockwise (not for discs)."""
        if self.type == "rectangle":
            return [(self.xmin, self.ymin), (self.xmax, self.ymin), (self.xmax, self.ymax),
                    (self.xmin, self.ymax)]
        return geometry.counter_clockwise(self.points)


@dataclass(frozen=True, kw_only=True)
class ForcingConfig:
    """Time-dependent external acceleration (added to physics.gravity):

        g(t) = g_0 + A sin(2 pi f t),  g_0 = physics.gravity before switch_time, then
        gravity_after (a switched or tilted gravity).
    """

    shake_amplitude: tuple[float, float] = spec(
        (0.0, 0.0), help="A = (Ax, Ay) of the shaking (m s-2); (0, 0) = no shaking")
    shake_frequency: float = spec(1.0, help="f of the shaking (Hz)", gt=0)
    switch_time: float | None = spec(
        None, help="time (s) at which gravity becomes gravity_after; null = never", ge=0)
    gravity_after: tuple[float, float] = spec(
        (0.0, -9.81), help="gravity (m s-2) after switch_time")

    @property
    def time_dependent(self) -> bool:
        return self.switch_time is not None or any(a != 0 for a in self.shake_amplitude)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """A whole run. ``params`` holds the section of the chosen scenario."""

    scenario: str = spec("dam_break", help="scenario name (see `sphlab scenarios`)")
    domain: DomainConfig = spec(DomainConfig(), help="the box")
    fluids: tuple[FluidConfig, ...] = spec((FluidConfig(),), help="list of fluids")
    physics: PhysicsConfig = spec(PhysicsConfig(), help="force law")
    walls: WallConfig = spec(WallConfig(), help="walls")
    particles: ParticleConfig = spec(ParticleConfig(), help="resolution and mass")
    time: TimeConfig = spec(TimeConfig(), help="time stepping")
    stability: StabilityConfig = spec(StabilityConfig(), help="instability detection")
    obstacles: tuple[ObstacleConfig, ...] = spec((), help="solid obstacles inside the box")
    forcing: ForcingConfig = spec(ForcingConfig(), help="time-dependent external forcing")
    params: Any = field(default=None, metadata={"help": "scenario section", "internal": True})

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as plain data (round-trips through sphlab.config_from_dict)."""
        out = to_plain(self)
        out.pop("params")
        out[self.scenario] = to_plain(self.params)
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def results_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` without the keys that cannot change a record (RESUMABLE_CHANGES:
        a checkpoint interval), as JSON data: what a run's results are a function of."""
        import json

        out = json.loads(json.dumps(self.to_dict()))
        for key in RESUMABLE_CHANGES:
            section, name = key.split(".")
            out.get(section, {}).pop(name, None)
        return out

    def results_sha256(self) -> str:
        """SHA-256 of :meth:`results_dict` as sorted JSON: one run's identity (the workflow
        reruns a simulation when it changes, not when its config file is only touched or
        commented)."""
        import hashlib
        import json

        text = json.dumps(self.results_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()



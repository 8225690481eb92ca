"""The run plan: every fact a run needs, resolved once from the config and its scenario.

:func:`make_plan` asks the scenario for its initial state, boundary, obstacles, sources
and buffers, resolves h, the bins, dt and the number of steps and checks them against the
limits (numpy only; :func:`run_size` stops here), then sets the masses (the mass rule)
and freezes the result in a :class:`RunPlan`. The time loop
(:func:`sphlab.simulation.run`) reads only the plan; nothing asks the config or the
scenario registry again. Each boundary variant comes with its own advance kernel
(:attr:`RunPlan.advance`), chosen here, so the loop has no branches on the geometry; the
density formulation (``physics.density``) likewise comes as :attr:`RunPlan.density`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sphlab.boundaries.circle import count_outside, reflect_circle
from sphlab.boundaries.obstacles import (
    count_inside_moving,
    inside_mask,
    obstacle_arrays,
    reflect_obstacles,
)
from sphlab.boundaries.sources import Source
from sphlab.boundaries.walls import reflect_walls_sides
from sphlab.config import ObstacleConfig, SimConfig
from sphlab.grid import MAX_BINS, Grid, make_grid
from sphlab.integrate import default_dt, semi_implicit_euler
from sphlab.kernels import advance_in_box, count_violations
from sphlab.limits import Limits, memory_need, n_frames, output_bytes
from sphlab.neighbors import NeighborSearch
from sphlab.particles import Particles
from sphlab.physics import compute_density, scale_by_mass
from sphlab.scenarios import InitialState, get_scenario
from sphlab.spec import ConfigError

MAX_COUNTED_LINES = 4_000_000  # lattice lines a particle count at DAG time may take


@dataclass(frozen=True)
class Forcing:
    """g(t) = g_0 + A sin(2 pi f t), g_0 = gravity, or gravity_after once t >= switch_time
    (m s-2)."""

    gravity: tuple[float, float]
    amplitude: tuple[float, float] = (0.0, 0.0)
    frequency: float = 1.0
    switch_time: float | None = None
    gravity_after: tuple[float, float] = (0.0, -9.81)

    @property
    def time_dependent(self) -> bool:
        return self.switch_time is not None or any(a != 0 for a in self.amplitude)

    def at(self, t: float) -> tuple[float, float]:
        g0 = self.gravity
        if self.switch_time is not None and t >= self.switch_time:
            g0 = self.gravity_after
        # no shaking: no phase (a frequency of 1e308 would overflow 2 pi f t)
        phase = math.sin(2.0 * math.pi * self.frequency * t) if any(self.amplitude) else 0.0
        return (float(g0[0] + self.amplitude[0] * phase),
                float(g0[1] + self.amplitude[1] * phase))


@dataclass(frozen=True)
class Boundary:
    """The domain's walls: the box (left/right sides possibly open) or a circle."""

    kind: str  # "walls" or "circle"
    xmin: float  # the hashing box (for a circle: its bounding square)
    xmax: float
    ymin: float
    ymax: float
    beta: float
    r_max: float = 0.0  # circle radius (m), centred at (0, 0)
    open_left: bool = False
    open_right: bool = False

    @property
    def is_open(self) -> bool:
        return self.open_left or self.open_right

    @property
    def box(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.xmax, self.ymin, self.ymax)


@dataclass(frozen=True)
class Obstacles:
    """Obstacle geometry as the kernels take it (see :mod:`sphlab.boundaries.obstacles`)."""

    configs: tuple[ObstacleConfig, ...]
    discs: np.ndarray
    verts: np.ndarray
    offsets: np.ndarray
    exposed: np.ndarray


@dataclass(frozen=True)
class Checks:
    """When a run is declared unstable (see :mod:`sphlab.simulation`)."""

    max_density_ratio: float
    vmax2: float  # (h / dt)^2: faster particles would skip the neighbour search
    energy: bool  # whether the total-energy check runs
    energy_every: int
    max_energy_growth: float
    xref: float  # the box corner lowest in the potential (potential energy >= 0)
    yref: float
    energy_text: str  # the run record's ``energy_check``


@dataclass(frozen=True)
class RunPlan:
    """A run, fully resolved (SI units). ``particles`` is the initial state (a run works on
    a copy); ``sources`` are templates whose counters start at zero (likewise copied)."""

    cfg: SimConfig  # for the run record only; the loop does not read it
    particles: Particles
    spacing: float
    h: float
    dt: float
    n_steps: int
    save_every: int
    kappa: float
    mu: float
    boundary: Boundary
    grid: Grid
    obstacles: Obstacles | None
    sources: tuple[Source, ...]
    buffers: tuple[float, float, float, float] | None
    forcing: Forcing
    checks: Checks
    fluid_area: tuple[float, ...]
    mass_scale: tuple[float, ...]
    mass_of_fluid: np.ndarray  # per fluid (kg m-1): the mass of an emitted particle
    rho0_of_fluid: np.ndarray
    n_initial: int
    checkpoint_every: float | None
    advance: Callable = field(repr=False)  # (x, y, u, v, fx, fy, rho, fixed) -> (nan, out, fast)
    # (search, x, y, mass, rho) -> (offsets, ids): the neighbour lists and rho^n
    density: Callable = field(repr=False)
    density_name: str = "seed"  # physics.density

    @property
    def n_capacity(self) -> int:
        return len(self.particles)

    def new_sources(self) -> list[Source]:
        return [copy.deepcopy(src) for src in self.sources]


def resolve_h(cfg: SimConfig, spacing: float) -> float:
    """h from the config: absolute, or h_factor times the initial spacing."""
    return cfg.particles.smoothing_length(spacing)


@dataclass(frozen=True)
class _Layout:
    """What :func:`make_plan` resolves before the mass rule: numpy only, no kernels."""

    boundary: Boundary
    obstacles: Obstacles | None
    state: Any  # the scenario's initial state (particles without masses)
    sources: tuple[Source, ...]
    h: float
    grid: Grid
    dt: float
    n_steps: int
    n_capacity: int


@dataclass(frozen=True)
class RunSize:
    """How large the run of a config is, known before it runs (:func:`run_size`)."""

    n_steps: int
    n_capacity: int  # particle slots (more than the initial particles with sources)
    n_bins: int
    save_every: int
    serial: bool = False  # the record numbers its particles (a run with sources)
    neighbours: float = 0.0  # about pi (h / spacing)^2 a particle

    @property
    def memory_bytes(self) -> float:
        """The memory the run is allowed for (:func:`sphlab.limits.memory_need`)."""
        return memory_need(self.n_capacity, self.n_bins, self.neighbours)

    @property
    def n_frames(self) -> int:
        """Frames its finished record holds (:func:`sphlab.limits.n_frames`)."""
        return n_frames(self.n_steps, self.save_every)

    @property
    def record_bytes(self) -> float:
        """The size of its finished record, uncompressed: what a reader that loads it
        holds in memory (:func:`sphlab.limits.output_bytes`)."""
        return output_bytes(self.n_steps, self.save_every, self.n_capacity, self.serial)


def run_size(cfg: SimConfig, limits: Limits | None = None) -> RunSize:
    """Steps, particle slots and bins of the run of ``cfg``, with the checks of
    :func:`make_plan` up to and including ``limits`` (h, bins, dt, t_end, the particle
    cap, steps, memory, output size), but without the mass rule: no kernel is loaded or
    compiled, so the workflow can call it for every point while Snakemake builds the DAG."""
    lay = _layout(cfg, limits or Limits(), None)
    return RunSize(lay.n_steps, lay.n_capacity, lay.grid.n_bins, cfg.time.save_every,
                   bool(lay.sources), neighbours(lay.h, lay.state.spacing))


def make_plan(cfg: SimConfig, limits: Limits | None = None,
              output: str | None = None, serial: bool | None = None,
              held: float = 0.0) -> RunPlan:
    """Resolve ``cfg`` into a :class:`RunPlan`.

    Raises ConfigError for derived quantities out of range (h, bins, dt, t_end, the
    particle cap), for runs beyond ``limits`` (particles before the initial state is
    built, then steps, memory and the size of the record at ``output``), then for masses
    that are not finite. serial: whether that record numbers its particles (its size
    counts them); None: as a new record does, when the run has sources (an extension of
    a record written before the serial numbers existed passes False). held: bytes of
    the record already on disk there (a resumed run's partial record)."""
    scenario = get_scenario(cfg.scenario)
    lay = _layout(cfg, limits or Limits(), output, serial, held)
    boundary, obstacles, state, sources, h = (lay.boundary, lay.obstacles, lay.state,
                                              lay.sources, lay.h)
    p = state.particles
    rho0_f = np.array([f.rho0 for f in cfg.fluids])
    with np.errstate(over="ignore", invalid="ignore"):  # refused just below if not finite
        mass_of_fluid, scale = _set_masses(p, state, cfg, h, boundary.box, rho0_f)
    if not (np.all(np.isfinite(p.mass)) and np.all(np.isfinite(scale))):
        raise ConfigError("fluids", [f.rho0 for f in cfg.fluids], "rest densities whose "
                          "particle masses are finite numbers")
    dt, n_steps, grid, n0, cap = lay.dt, lay.n_steps, lay.grid, len(p), lay.n_capacity
    if sources:
        p = _with_empty_slots(p, cap - n0, sources, rho0_f, mass_of_fluid)
    ph = cfg.physics
    f = cfg.forcing
    forcing = Forcing(gravity=tuple(ph.gravity), amplitude=tuple(f.shake_amplitude),
                      frequency=f.shake_frequency, switch_time=f.switch_time,
                      gravity_after=tuple(f.gravity_after))
    checks = _checks(cfg, forcing, boundary, bool(sources), h, dt)
    return RunPlan(
        cfg=cfg, particles=p, spacing=state.spacing, h=h, dt=dt, n_steps=n_steps,
        save_every=cfg.time.save_every, kappa=ph.kappa, mu=ph.mu, boundary=boundary,
        grid=grid, obstacles=obstacles, sources=sources, buffers=scenario.buffers(cfg, h),
        forcing=forcing, checks=checks, fluid_area=tuple(state.fluid_area),
        mass_scale=tuple(scale), mass_of_fluid=mass_of_fluid, rho0_of_fluid=rho0_f,
        n_initial=n0, checkpoint_every=cfg.time.checkpoint_every,
        advance=_advance_kernel(boundary, obstacles, dt),
        density=density_step(ph.density, len(p)), density_name=ph.density)


def _layout(cfg: SimConfig, limits: Limits, output: str | None,
            serial: bool | None = None, held: float = 0.0) -> _Layout:
    """The box, obstacles, initial state, sources, h, grid, dt and steps of ``cfg``, each
    checked, and the run checked against ``limits``."""
    scenario = get_scenario(cfg.scenario)
    xmin, xmax, ymin, ymax = scenario.box(cfg)
    estimate, counted = _particle_estimate(cfg, (xmax - xmin, ymax - ymin), limits)
    limits.check_particles(*estimate)
    boundary = Boundary(kind=scenario.boundary, xmin=xmin, xmax=xmax, ymin=ymin, ymax=ymax,
                        beta=cfg.walls.beta,
                        r_max=cfg.params.r_max if scenario.boundary == "circle" else 0.0,
                        open_left=scenario.open_sides[0], open_right=scenario.open_sides[1])
    spacing = scenario.spacing(cfg)
    obstacle_cfgs = tuple(cfg.obstacles) + tuple(scenario.obstacles(cfg))
    checked = None  # (particles, spacing) the run was checked with before its state existed
    if spacing is not None:  # h, bins, dt and steps checked before any particle exists
        h, grid, dt, dt_origin, n_steps = _resolution(cfg, limits, (xmin, xmax, ymin, ymax),
                                                      spacing)
        n0 = counted if counted is not None else scenario.particle_count(cfg)
        if n0 is not None and not obstacle_cfgs:  # exact: no obstacle drops particles
            # so memory and record size too (a record too large for any disk is refused
            # at `snakemake -n` without building its lattice)
            early = scenario.make_sources(cfg, spacing)
            cap = _capacity(cfg, n0, bool(early))
            for src in early:  # in the order of the checks after the state
                _check_emission(src, dt, cap)
            limits.check_run(n_steps=n_steps, n_capacity=cap, n_bins=grid.n_bins,
                             save_every=cfg.time.save_every, output=output,
                             **_steps_key(cfg), dt_origin=dt_origin,
                             serial=bool(early) if serial is None else serial, held=held,
                             neighbours=neighbours(h, spacing), **_h_key(cfg))
            checked = (n0, spacing)
    obstacles = None
    if obstacle_cfgs:
        obstacles = Obstacles(obstacle_cfgs, *obstacle_arrays(obstacle_cfgs, boundary.box))
    state = scenario.make_initial_state(cfg)
    sources = tuple(scenario.make_sources(cfg, state.spacing))
    if obstacles is not None:  # no fluid starts inside an obstacle (fixed particles may)
        state = _drop_inside_obstacles(state, len(cfg.fluids), obstacles)
        if not (~state.particles.fixed).any() and not sources:
            raise ConfigError("obstacles", [o.type for o in obstacle_cfgs],
                              "obstacles that leave some fluid outside them: every fluid "
                              "particle of the initial state starts inside one")
    p = state.particles
    h, grid, dt, dt_origin, n_steps = _resolution(cfg, limits, (xmin, xmax, ymin, ymax),
                                                  state.spacing)
    n0 = len(p)
    cap = _capacity(cfg, n0, bool(sources))
    for src in sources:
        _check_emission(src, dt, cap)
    if checked != (n0, state.spacing):  # not checked yet, or (a defect) with other numbers
        limits.check_run(n_steps=n_steps, n_capacity=cap, n_bins=grid.n_bins,
                         save_every=cfg.time.save_every, output=output, **_steps_key(cfg),
                         dt_origin=dt_origin, held=held,
                         serial=bool(sources) if serial is None else serial,
                         neighbours=neighbours(h, state.spacing), **_h_key(cfg))
    return _Layout(boundary=boundary, obstacles=obstacles, state=state, sources=sources,
                   h=h, grid=grid, dt=dt, n_steps=n_steps, n_capacity=cap)


def _capacity(cfg: SimConfig, n0: int, has_sources: bool) -> int:
    """The particle slots of a run whose initial state has ``n0`` particles: n0, or with
    sources particles.max_particles (default 1.5 n0), at least n0."""
    if not has_sources:
        return n0
    cap = cfg.particles.max_particles or int(1.5 * n0)
    if cap < n0:
        raise ConfigError("particles.max_particles", cap,
                          f">= the {n0} particles of the initial state")
    return cap


def _check_emission(src: Source, dt: float, cap: int) -> None:
    """Refuse a source that would emit more particles in one step than the run has
    slots (its rows would all be skipped, and the count of rows due would not be a
    number a step can hold). A source fast enough to break the CFL limit, but not this,
    runs, and the run records it as unstable."""
    per_step = src.speed * dt / src.row_gap * src.row_size
    if not per_step <= cap:
        fastest = cap * src.row_gap / (dt * src.row_size)
        raise ConfigError(src.speed_key, src.speed,
                          f"a speed of at most {fastest:.4g} m/s: at dt = {dt:.4g} s the "
                          f"source would emit {per_step:.4g} particles a step, more than the "
                          f"run's {cap} particle slots")


def neighbours(h: float, spacing: float) -> float:
    """About how many neighbours a particle of a lattice of ``spacing`` has within h:
    pi (h / spacing)^2 (what the neighbour lists take memory for)."""
    return math.pi * (h / spacing) ** 2


def _h_key(cfg: SimConfig) -> dict[str, Any]:
    """The key (and value) that sets h, for messages."""
    if cfg.particles.h is not None:
        return {"h_key": "particles.h", "h_value": cfg.particles.h}
    return {"h_key": "particles.h_factor", "h_value": cfg.particles.h_factor}


def _steps_key(cfg: SimConfig) -> dict[str, Any]:
    """The key (and value) that sets the number of steps, for messages."""
    if cfg.time.dt is not None:
        return {"steps_key": "time.dt", "steps_value": cfg.time.dt}
    return {"steps_key": "time.t_end", "steps_value": cfg.time.t_end}


def _resolution(cfg: SimConfig, limits: Limits, box: tuple[float, float, float, float],
                spacing: float) -> tuple[float, Grid, float, str, int]:
    """(h, grid, dt, where dt comes from, steps) from the initial spacing, each checked:
    h > spacing, at most MAX_BINS bins, at least one step, at most limits.max_steps."""
    xmin, xmax, ymin, ymax = box
    h = resolve_h(cfg, spacing)
    if not h > spacing:
        raise ConfigError("particles.h", h, f"a smoothing length > the initial spacing "
                          f"{spacing:.6g} m (else the lattice has no neighbours)")
    grid = make_grid(xmin, xmax, ymin, ymax, h)
    if grid.n_bins > MAX_BINS:
        pc = cfg.particles
        origin = ("particles.h" if pc.h is not None else
                  f"particles.h_factor = {pc.h_factor:g} x the spacing {spacing:.4g} m of "
                  + ("particles.spacing" if pc.spacing is not None
                     else f"particles.n_particles = {pc.n_particles:g}"))
        raise ConfigError("domain", [xmin, xmax, ymin, ymax],
                          f"at most {MAX_BINS:.0e} bins of size h = {h:.4g} m (got "
                          f"{grid.n_bins:.3g}; up to 8 bytes of bin starts each): a smaller "
                          f"domain or a coarser resolution (h from {origin})")
    dt, dt_origin = _time_step(cfg, h, ymax - ymin)
    if cfg.time.t_end < dt * (1 - 1e-9):
        raise ConfigError("time.t_end", cfg.time.t_end,
                          f"at least one time step, dt = {dt:.6g} s")
    steps = cfg.time.t_end / dt - 1e-9
    n_steps = math.ceil(steps) if steps < 2**62 else 2**62
    limits.check_steps(max(n_steps, steps), **_steps_key(cfg), dt_origin=dt_origin)
    _check_shaking(cfg.forcing, dt)
    return h, grid, dt, dt_origin, n_steps


def density_step(name: str, n_capacity: int) -> Callable:
    """The density step of the formulation ``name`` (``physics.density``), as one callable
    (search, x, y, mass, rho) -> (offsets, ids) on arrays in bin order (at most
    ``n_capacity`` long): the neighbour lists of :meth:`NeighborSearch.build` and rho^n of
    the first ``search.n_finite`` particles, written to ``rho``.

    ``seed``: seed Eq. 2, summed by the search itself (the loop as it always was, bit for
    bit). ``number_density``: rho_k = m_k n_k (:func:`sphlab.physics.scale_by_mass`), the
    number density n_k being Eq. 2 summed by the same search with unit masses; the same
    neighbour lists, one extra pass over N.
    """
    if name == "seed":
        def seed(search, x, y, mass, rho):
            return search.build(x, y, mass, rho)
        return seed
    if name != "number_density":
        raise ConfigError("physics.density", name, "'seed' or 'number_density'")
    ones = np.ones(n_capacity)

    def number_density(search, x, y, mass, rho):
        lists = search.build(x, y, ones, rho)  # n_k in rho
        n = search.n_finite
        scale_by_mass(mass[:n], rho[:n])
        return lists
    return number_density


def _check_shaking(f, dt: float) -> None:
    """A shaking (nonzero forcing.shake_amplitude) the time step samples: f below the
    Nyquist frequency 1/(2 dt) (at it, sin(2 pi f n dt) = 0 at every step; above it the
    shaking aliases to a slower one; 2 pi f t overflows for f near 1e308)."""
    nyquist = 0.5 / dt
    if any(a != 0 for a in f.shake_amplitude) and not f.shake_frequency < nyquist:
        raise ConfigError("forcing.shake_frequency", f.shake_frequency,
                          f"less than 1/(2 dt) = {nyquist:.4g} Hz, which the time step dt = "
                          f"{dt:.4g} s samples as no shaking (a faster one aliases to a "
                          "slower)")


def _particle_estimate(cfg: SimConfig, sides: tuple[float, float],
                       limits: Limits) -> tuple[tuple[float, str, Any, str], int | None]:
    """((an upper estimate of N, the key that sets it, that key's value, what the
    estimate is), the scenario's particle count if it was taken), before the initial
    state exists.

    With particles.spacing, the estimate is the hashing box's lattice, width height /
    spacing^2. When that would not fit in memory, the scenario's own particle count
    replaces it, if it has one (its fluid may fill a small part of the box) and the
    lattice has at most MAX_COUNTED_LINES lines (the count's time and memory go with
    them: about 0.1 kB and a few columns tested a line)."""
    pc = cfg.particles
    count = None
    if pc.spacing is not None:
        key, value = "particles.spacing", pc.spacing
        n = (sides[0] / pc.spacing) * (sides[1] / pc.spacing)  # spacing^2 would underflow
        if not math.isfinite(n):
            raise ConfigError(key, value, f"a spacing whose lattice in the {sides[0]:.4g} m x "
                              f"{sides[1]:.4g} m box can be counted (it would hold more "
                              "than 1e308 particles)")
        what = "up to {n:.3g} particles (the box's lattice)"
        lines = max(sides) / pc.spacing
        if not memory_need(n, 0) <= limits.max_memory and lines <= MAX_COUNTED_LINES:
            count = get_scenario(cfg.scenario).particle_count(cfg)
            if count is not None:
                n, what = float(count), "{n:.3g} particles"
    else:
        n, key, value = float(pc.n_particles), "particles.n_particles", pc.n_particles
        what = "{n:.3g} particles"
    if pc.max_particles is not None and pc.max_particles > n:
        n, key, value = float(pc.max_particles), "particles.max_particles", pc.max_particles
        what = "{n:.3g} particle slots"
    return (n, key, value, what.format(n=n)), count


def _time_step(cfg: SimConfig, h: float, height: float) -> tuple[float, str]:
    """(dt, where it comes from); ConfigError if it is not a positive finite number."""
    ph = cfg.physics
    if cfg.time.dt is not None:
        return cfg.time.dt, "time.dt"
    g = math.hypot(*ph.gravity)
    dt = default_dt(h, ph.kappa, ph.mu, min(f.rho0 for f in cfg.fluids), g, height,
                    cfg.time.cfl)
    # which bound of the default rule is the smallest (for messages)
    c = math.sqrt(ph.kappa)
    bounds = {"physics.kappa": h / (c + math.sqrt(2.0 * g * height)),
              "physics.mu": (min(f.rho0 for f in cfg.fluids) * h * h / (10.0 * ph.mu)
                             if ph.mu > 0 else math.inf),
              "physics.gravity": math.sqrt(h / g) if g > 0 else math.inf}
    origin = min(bounds, key=bounds.get)
    if not (dt > 0 and math.isfinite(dt)):
        raise ConfigError(origin, getattr(ph, origin.split(".")[1]),
                          f"a value giving a positive default time step (got dt = {dt!r} s "
                          f"with h = {h:.4g} m)")
    return dt, f"the default rule (limited by {origin}, h = {h:.3g} m)"


def _checks(cfg, forcing, boundary, has_sources, h, dt) -> Checks:
    gx, gy = forcing.gravity
    growth = cfg.stability.max_energy_growth
    if forcing.time_dependent:
        text = "off (time-dependent forcing)"
    elif has_sources or boundary.is_open:
        text = "off (sources or open boundaries)"
    elif growth is None:
        text = "off"
    else:
        text = f"on (max growth {growth:g}, every {cfg.stability.energy_every} steps)"
    return Checks(
        max_density_ratio=cfg.stability.max_density_ratio, vmax2=(h / dt) ** 2,
        energy=text.startswith("on"), energy_every=cfg.stability.energy_every,
        max_energy_growth=growth if growth is not None else math.inf,
        xref=boundary.xmin if gx <= 0 else boundary.xmax,
        yref=boundary.ymin if gy <= 0 else boundary.ymax, energy_text=text)


def _advance_kernel(b: Boundary, obstacles: Obstacles | None, dt: float) -> Callable:
    """Seed Eq. 5-6, the boundary's reflection (Eq. 7-8, the circle, obstacles) and the
    per-particle checks, as one callable (x, y, u, v, fx, fy, rho, fixed) ->
    (n_nonfinite, n_outside, n_too_fast), chosen for this geometry."""
    xmin, xmax, ymin, ymax, beta = b.xmin, b.xmax, b.ymin, b.ymax, b.beta
    lo = -math.inf if b.open_left else xmin
    hi = math.inf if b.open_right else xmax
    circle = b.kind == "circle"
    if not circle and obstacles is None:
        def advance_box(x, y, u, v, fx, fy, rho, fixed, vmax2):
            return advance_in_box(x, y, u, v, fx, fy, rho, fixed, dt, xmin, xmax, ymin, ymax,
                                  beta, b.open_left, b.open_right, vmax2)
        return advance_box

    scale = max(xmax - xmin, ymax - ymin)

    def advance_general(x, y, u, v, fx, fy, rho, fixed, vmax2):
        semi_implicit_euler(x, y, u, v, fx, fy, rho, fixed, dt)
        if circle:
            reflect_circle(x, y, u, v, fixed, b.r_max, beta)
        else:
            reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta, b.open_left,
                                b.open_right)
        if obstacles is not None:
            o = obstacles
            reflect_obstacles(x, y, u, v, fixed, o.discs, o.verts, o.offsets, o.exposed, beta,
                              scale)
            if not circle:  # a reflection off an obstacle may cross a wall
                reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta,
                                    b.open_left, b.open_right)
        n_nan, n_out, n_fast = count_violations(x, y, u, v, lo, hi, ymin, ymax, vmax2)
        if circle and not n_nan:
            n_out += count_outside(x, y, b.r_max)
        if obstacles is not None and not n_nan:
            n_out += count_inside_moving(x, y, fixed, obstacles.discs, obstacles.verts,
                                         obstacles.offsets)
        return n_nan, n_out, n_fast

    return advance_general


def _set_masses(p: Particles, state: InitialState, cfg, h, box, rho0_f):
    """Seed masses m = rho0 A / N per fluid (fixed particles: times fixed_mass_factor),
    then, with the ``normalize`` rule, per-fluid factors so that the mean initial density
    of each fluid is its rho0. Returns (mass of one particle of each fluid, factors)."""
    n_fluids = len(cfg.fluids)
    counts = np.bincount(p.fluid[~p.fixed], minlength=n_fluids)
    cell = state.spacing**2  # a fluid with no initial particles: m = rho0 A / N = rho0 s^2
    seed_mass = np.array([r * a / c if c > 0 else r * cell
                          for r, a, c in zip(rho0_f, state.fluid_area, counts)])
    factor = np.where(p.fixed, state.fixed_mass_factor, 1.0)
    p.mass[:] = seed_mass[p.fluid] * factor
    scale = np.ones(n_fluids)
    if cfg.particles.mass == "normalize" and len(p):
        scale = _normalizing_scale(p, cfg, h, counts, box)
        p.mass[:] = (seed_mass * scale)[p.fluid] * factor
    return seed_mass * scale, scale


def _normalizing_scale(p: Particles, cfg, h: float, counts, box) -> np.ndarray:
    """Per-fluid mass factors c_f so the mean initial density of each fluid is its rho0.

    Seed Eq. 2: rho is linear in the masses, rho_k = sum_g c_g A_{k g}, so the factors
    solve the F x F system mean_{k in f}(sum_g c_g A_{k g}) = rho0_f.
    Number density: rho_k = m_k n_k depends on the particle's own mass only, so in closed
    form c_f = rho0_f / (m_f mean_{k in f} n_k), m_f the seed mass of fluid f.
    """
    search = NeighborSearch(make_grid(*box, h), h, len(p))
    order = search.sort(p.x, p.y)
    if search.n_finite != len(p):
        raise ValueError(f"the initial state of {cfg.scenario!r} has non-finite positions")
    offsets, ids = search.build(p.x[order], p.y[order])
    x, y, fluid, mass = p.x[order], p.y[order], p.fluid[order], p.mass[order]
    moving = ~p.fixed[order]
    n_fluids = len(cfg.fluids)
    present = [f for f in range(n_fluids) if counts[f] > 0]
    if cfg.physics.density == "number_density":
        number = search.rho  # n_k: the search's Eq. 2 with unit masses
        scale = np.ones(n_fluids)
        for f in present:
            sel = (fluid == f) & moving
            scale[f] = cfg.fluids[f].rho0 / (mass[sel] * number[sel]).mean()
        return scale
    a = np.zeros((len(present), len(present)))
    rho = np.empty(len(p))
    for col, g in enumerate(present):
        m = np.where(fluid == g, mass, 0.0)
        compute_density(x, y, m, h, offsets, ids, rho)
        for row, f in enumerate(present):
            a[row, col] = rho[(fluid == f) & moving].mean()
    target = np.array([cfg.fluids[f].rho0 for f in present])
    sol = np.linalg.solve(a, target)
    scale = np.ones(n_fluids)
    scale[present] = sol
    return scale


def _with_empty_slots(p: Particles, n_extra: int, sources, rho0_f, mass_of_fluid):
    """Append n_extra empty slots (NaN positions, active = 0), shared among the sources'
    fluids; a slot keeps its fluid for the whole run."""
    fluids = np.array([src.fluid for src in sources])
    slot_fluid = fluids[np.arange(n_extra) % fluids.size].astype(np.int32)
    nan = np.full(n_extra, np.nan)
    extra = Particles.create(nan, nan, u=nan, v=nan, rho0=rho0_f[slot_fluid],
                             fluid=slot_fluid, mass=mass_of_fluid[slot_fluid])
    extra.active[:] = 0
    merged = Particles(**{name: np.concatenate([getattr(p, name), getattr(extra, name)])
                          for name in p.__dataclass_fields__})
    merged.id[:] = np.arange(len(merged))
    return merged


def _drop_inside_obstacles(state: InitialState, n_fluids: int, obstacles: Obstacles
                           ) -> InitialState:
    """The initial state without the fluid particles that start inside an obstacle (the
    fluid areas shrink in proportion)."""
    p = state.particles
    inside = np.zeros(len(p), dtype=np.bool_)
    inside_mask(p.x, p.y, obstacles.discs, obstacles.verts, obstacles.offsets, inside)
    keep = ~inside | p.fixed
    before = np.bincount(p.fluid[~p.fixed], minlength=n_fluids)
    after = np.bincount(p.fluid[keep & ~p.fixed], minlength=n_fluids)
    area = tuple(a * (k / b) if b else 0.0
                 for a, k, b in zip(state.fluid_area, after, before))
    kept = Particles.create(p.x[keep], p.y[keep], u=p.u[keep], v=p.v[keep],
                            rho0=p.rho0[keep], fluid=p.fluid[keep], fixed=p.fixed[keep])
    return InitialState(particles=kept, spacing=state.spacing, fluid_area=area,
                        fixed_mass_factor=state.fixed_mass_factor)

"""The time loop: set-up, output schedule, stability checks and progress.

One step (seed Eq. 1-8), for n = 0, 1, ...:
  bins + neighbour lists of x^n -> rho^n (Eq. 2) -> [frame n saved: x^n, v^n, rho^n]
  -> f^n (Eq. 3-4) -> v^{n+1}, x^{n+1} (Eq. 5-6) -> walls (Eq. 7-8) -> checks.
So a saved frame holds a configuration and its own density, and frame n+1 follows from
frame n by exactly one application of the equations when save_every = 1.

A run becomes ``unstable`` (and stops, with the file still written) at the first step
where a position or velocity is not finite (``nonfinite``), a particle is outside the box
after the reflection (``outside``), a particle would move more than h in one step, which
breaks the neighbour search (``cfl``: |v| dt > h), some rho/rho0 exceeds
``stability.max_density_ratio`` (``density``: particles collapsing onto each other), or
the total energy E (kinetic + potential in g + internal energy of the equation of state,
see :func:`total_energy`), checked every ``stability.energy_every`` steps, exceeds
``stability.max_energy_growth`` times its initial value
(``energy``: in a closed box with beta <= 1 and mu >= 0 the energy of the continuous
system can only decay, so growth is a numerical instability). x_ref is the corner of the
box lowest in the potential, so the potential energy is >= 0. The energy is checked right
after the density of every ``energy_every``-th configuration and of the last one (it
costs a logarithm per particle), so an energy instability is caught up to
energy_every - 1 steps late, possibly as one of the other kinds.
"""

from __future__ import annotations

import math
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit, prange

from sphlab.boundaries.circle import count_outside, reflect_circle
from sphlab.boundaries.obstacles import (count_inside_moving, inside_mask, obstacle_arrays,
                                         reflect_obstacles)
from sphlab.boundaries.open import apply_buffers, emit, remove_outflow
from sphlab.boundaries.walls import reflect_1d, reflect_walls_sides
from sphlab.config import ConfigError, SimConfig
from sphlab.grid import MAX_BINS, make_grid
from sphlab.integrate import default_dt, euler_update, semi_implicit_euler
from sphlab.neighbors import NeighborSearch
from sphlab.particles import STATE_FIELDS, Particles
from sphlab.physics import compute_density, pair_forces, particle_factors
from sphlab.scenarios import all_obstacles, boundary_kind, get_scenario, hashing_box, open_sides


class FrameSink(Protocol):
    def write_frame(self, step: int, t: float, particles: Particles,
                    g: tuple[float, float] = ..., flux: tuple[float, float] = ...) -> None: ...


@dataclass(frozen=True)
class RunSetup:
    """Everything resolved before the first step (all SI units)."""

    particles: Particles
    spacing: float
    h: float
    dt: float
    n_steps: int
    fluid_area: tuple[float, ...]
    mass_scale: tuple[float, ...]
    sources: tuple = ()  # boundaries.open.Source objects (mutable counters)
    mass_of_fluid: tuple[float, ...] = ()
    n_initial: int = 0


@dataclass(frozen=True)
class RunResult:
    status: str  # "ok" or "unstable"
    step: int  # last step computed (the failing one when unstable)
    reason: str  # "" when ok
    n_frames: int
    wall_seconds: float
    max_neighbors: int


def resolve_h(cfg: SimConfig, spacing: float) -> float:
    """h from the config: absolute, or h_factor times the initial spacing."""
    return cfg.particles.h if cfg.particles.h is not None else cfg.particles.h_factor * spacing


def setup(cfg: SimConfig) -> RunSetup:
    """Initial state, h, masses (the mass rule), dt, the number of steps and, for open
    scenarios, the sources and the empty slots up to particles.max_particles."""
    module = get_scenario(cfg.scenario)
    state = module.make_initial_state(cfg)
    p = state.particles
    obstacles = all_obstacles(cfg)
    if obstacles:  # no fluid starts inside an obstacle (fixed particles may)
        p, fluid_area = _drop_inside_obstacles(p, state.fluid_area, cfg, obstacles)
        state = type(state)(particles=p, spacing=state.spacing, fluid_area=fluid_area,
                            fixed_mass_factor=state.fixed_mass_factor)
        if not (~p.fixed).any() and not hasattr(module, "make_sources"):
            raise ConfigError("obstacles", [o.type for o in obstacles],
                              "obstacles that leave some fluid outside them: every fluid "
                              "particle of the initial state starts inside one")
    h = resolve_h(cfg, state.spacing)
    if not h > state.spacing:
        raise ConfigError("particles.h", h, f"a smoothing length > the initial spacing "
                          f"{state.spacing:.6g} m (else the lattice has no neighbours)")
    xmin, xmax, ymin, ymax = hashing_box(cfg)
    n_bins = make_grid(xmin, xmax, ymin, ymax, h).n_bins
    if n_bins > MAX_BINS:
        raise ConfigError("domain", [xmin, xmax, ymin, ymax],
                          f"at most {MAX_BINS:.0e} bins of size h = {h:.4g} m (got "
                          f"{n_bins:.3g}; about 170 bytes of tables each): a smaller domain "
                          "or a coarser resolution")
    n_fluids = len(cfg.fluids)
    moving = ~p.fixed
    counts = np.bincount(p.fluid[moving], minlength=n_fluids)
    rho0_f = np.array([f.rho0 for f in cfg.fluids])
    cell = state.spacing**2  # a fluid with no initial particles: m = rho0 A / N = rho0 s^2
    seed_mass = np.array([r * a / c if c > 0 else r * cell
                          for r, a, c in zip(rho0_f, state.fluid_area, counts)])
    factor = np.where(p.fixed, state.fixed_mass_factor, 1.0)
    p.mass[:] = seed_mass[p.fluid] * factor
    scale = np.ones(n_fluids)
    if cfg.particles.mass == "normalize" and len(p):
        scale = _normalizing_scale(p, cfg, h, counts)
        p.mass[:] = (seed_mass * scale)[p.fluid] * factor
    mass_of_fluid = seed_mass * scale
    if cfg.time.dt is not None:
        dt = cfg.time.dt
    else:
        dt = default_dt(h, cfg.physics.kappa, cfg.physics.mu, min(f.rho0 for f in cfg.fluids),
                        math.hypot(*cfg.physics.gravity), ymax - ymin, cfg.time.cfl)
    if cfg.time.t_end < dt * (1 - 1e-9):
        raise ConfigError("time.t_end", cfg.time.t_end,
                          f"at least one time step, dt = {dt:.6g} s")
    n_steps = math.ceil(cfg.time.t_end / dt - 1e-9)
    sources = tuple(module.make_sources(cfg, state.spacing)) if hasattr(
        module, "make_sources") else ()
    n0 = len(p)
    if sources:
        cap = cfg.particles.max_particles or int(1.5 * n0)
        if cap < n0:
            raise ConfigError("particles.max_particles", cap,
                              f">= the {n0} particles of the initial state")
        p = _with_empty_slots(p, cap - n0, sources, rho0_f, mass_of_fluid)
    return RunSetup(p, state.spacing, h, dt, n_steps, state.fluid_area, tuple(scale),
                    sources, tuple(mass_of_fluid), n0)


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


def _drop_inside_obstacles(p: Particles, fluid_area, cfg: SimConfig, obstacles):
    discs, verts, offsets, _ = obstacle_arrays(obstacles)
    inside = np.zeros(len(p), dtype=np.bool_)
    inside_mask(p.x, p.y, discs, verts, offsets, inside)
    keep = ~inside | p.fixed
    n_f = len(cfg.fluids)
    before = np.bincount(p.fluid[~p.fixed], minlength=n_f)
    after = np.bincount(p.fluid[keep & ~p.fixed], minlength=n_f)
    area = tuple(a * (k / b) if b else 0.0 for a, k, b in zip(fluid_area, after, before))
    kept = Particles.create(p.x[keep], p.y[keep], u=p.u[keep], v=p.v[keep], rho0=p.rho0[keep],
                            fluid=p.fluid[keep], fixed=p.fixed[keep])
    return kept, area


def external_acceleration(cfg: SimConfig, t: float) -> tuple[float, float]:
    """g(t) = g_0 + A sin(2 pi f t), g_0 = physics.gravity, or forcing.gravity_after once
    t >= forcing.switch_time (m s-2)."""
    f = cfg.forcing
    g0 = cfg.physics.gravity
    if f.switch_time is not None and t >= f.switch_time:
        g0 = f.gravity_after
    phase = math.sin(2.0 * math.pi * f.shake_frequency * t)
    return (float(g0[0] + f.shake_amplitude[0] * phase),
            float(g0[1] + f.shake_amplitude[1] * phase))


def _normalizing_scale(p: Particles, cfg: SimConfig, h: float, counts) -> np.ndarray:
    """Per-fluid mass factors c_f so the mean initial density of each fluid is its rho0.

    rho is linear in the masses, rho_k = sum_g c_g A_{k g}, so the factors solve the
    F x F system mean_{k in f}(sum_g c_g A_{k g}) = rho0_f.
    """
    search = NeighborSearch(make_grid(*hashing_box(cfg), h), h, len(p))
    order = search.sort(p.x, p.y)
    if search.n_finite != len(p):
        raise ValueError(f"the initial state of {cfg.scenario!r} has non-finite positions")
    offsets, ids = search.build(p.x[order], p.y[order])
    x, y, fluid, mass = p.x[order], p.y[order], p.fluid[order], p.mass[order]
    moving = ~p.fixed[order]
    n_fluids = len(cfg.fluids)
    present = [f for f in range(n_fluids) if counts[f] > 0]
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


@njit(cache=True, inline="always")
def _violation(x, y, u, v, xmin, xmax, ymin, ymax, vmax2):
    """0 for a healthy particle, else 1 (non-finite), 2 (outside the box), 3 (|v| > h/dt)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(u) and math.isfinite(v)):
        return 1
    if x < xmin or x > xmax or y < ymin or y > ymax:
        return 2
    if u * u + v * v > vmax2:
        return 3
    return 0


@njit(parallel=True, cache=True)
def _count_violations(x, y, u, v, xmin, xmax, ymin, ymax, vmax2):
    """(non-finite, outside the box, faster than h/dt) particle counts."""
    n_nan = 0
    n_out = 0
    n_fast = 0
    for k in prange(x.shape[0]):
        kind = _violation(x[k], y[k], u[k], v[k], xmin, xmax, ymin, ymax, vmax2)
        n_nan += kind == 1
        n_out += kind == 2
        n_fast += kind == 3
    return n_nan, n_out, n_fast


@njit(parallel=True, cache=True)
def _advance_in_box(x, y, u, v, fx, fy, rho, fixed, dt, xmin, xmax, ymin, ymax, beta,
                    open_left, open_right, vmax2):
    """Seed Eq. 5-6, then the walls of Eq. 7-8 (left/right side possibly open), then the
    checks of :func:`_count_violations`, in one pass: the same operations per particle as
    semi_implicit_euler, reflect_walls_sides and _count_violations in turn (for a box
    without obstacles), without three passes over the arrays."""
    lo = -np.inf if open_left else xmin
    hi = np.inf if open_right else xmax
    n_nan = 0
    n_out = 0
    n_fast = 0
    for k in prange(x.shape[0]):
        if not fixed[k]:
            xk, yk, uk, vk = euler_update(x[k], y[k], u[k], v[k], fx[k], fy[k], rho[k], dt)
            xk, uk = reflect_1d(xk, uk, lo, hi, beta)
            yk, vk = reflect_1d(yk, vk, ymin, ymax, beta)
            x[k], y[k], u[k], v[k] = xk, yk, uk, vk
        kind = _violation(x[k], y[k], u[k], v[k], lo, hi, ymin, ymax, vmax2)
        n_nan += kind == 1
        n_out += kind == 2
        n_fast += kind == 3
    return n_nan, n_out, n_fast


def _reorder(p: Particles, order: np.ndarray, scratch: dict[str, np.ndarray]) -> None:
    """Put the state arrays in bin order, new[i] = old[order[i]] (buffers are swapped)."""
    old = [getattr(p, name) for name in STATE_FIELDS]
    new = [scratch.get(name) for name in STATE_FIELDS]
    for i, (a, b) in enumerate(zip(old, new)):
        if b is None or b.shape != a.shape:
            new[i] = np.empty_like(a)
    _permute_state(order, *old, *new)
    for name, a, b in zip(STATE_FIELDS, old, new):
        setattr(p, name, b)
        scratch[name] = a


@njit(parallel=True, cache=True)
def _permute_state(order, x, y, u, v, mass, rho0, fluid, fixed, id_, active,
                   ox, oy, ou, ov, omass, orho0, ofluid, ofixed, oid, oactive):
    """o<field>[i] = <field>[order[i]] for the STATE_FIELDS (in that order), one pass."""
    for ii in prange(order.shape[0]):
        i = np.uint64(ii)
        k = np.uint64(order[i])
        ox[i] = x[k]
        oy[i] = y[k]
        ou[i] = u[k]
        ov[i] = v[k]
        omass[i] = mass[k]
        orho0[i] = rho0[k]
        ofluid[i] = fluid[k]
        ofixed[i] = fixed[k]
        oid[i] = id_[k]
        oactive[i] = active[k]


_CHUNKS = 64  # fixed chunking: parallel reductions whose result ignores the thread count


@njit(parallel=True, cache=True)
def total_energy(x, y, u, v, mass, rho, rho0, kappa, gx, gy, xref, yref):
    """E = sum_k m_k [ |v_k|^2 / 2 - g . (x_k - x_ref) + e(rho_k) ]  (J m-1, per unit depth)

    with the internal (elastic) energy per unit mass of p = kappa (rho - rho0),
    e(rho) = kappa [ln(rho / rho0) + rho0 / rho - 1] >= 0. Summed in fixed chunks, so the
    value (and the stability verdict) is the same for any number of threads.
    """
    n = x.shape[0]
    part = np.zeros(_CHUNKS)
    for c in prange(_CHUNKS):
        e = 0.0
        for k in range(c * n // _CHUNKS, (c + 1) * n // _CHUNKS):
            ratio = rho[k] / rho0[k]
            internal = kappa * (math.log(ratio) + 1.0 / ratio - 1.0)
            e += mass[k] * (0.5 * (u[k] * u[k] + v[k] * v[k]) - gx * (x[k] - xref)
                            - gy * (y[k] - yref) + internal)
        part[c] = e
    total = 0.0
    for c in range(_CHUNKS):  # serial: numba would turn part.sum() into a parallel reduction
        total += part[c]
    return total


def run(cfg: SimConfig, sink: FrameSink | None = None, *, setup_: RunSetup | None = None,
        progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run the simulation of ``cfg``; saved frames go to ``sink``.

    progress(step, n_steps) is called now and then (about every 1% of the run).
    """
    t0 = _time.perf_counter()
    s = setup_ if setup_ is not None else setup(cfg)
    p = s.particles
    xmin, xmax, ymin, ymax = hashing_box(cfg)
    circle = boundary_kind(cfg) == "circle"
    r_max = cfg.params.r_max if circle else 0.0
    ph = cfg.physics
    gx, gy = (float(g) for g in ph.gravity)
    obstacles = all_obstacles(cfg)
    ob_discs, ob_verts, ob_offsets, ob_exposed = obstacle_arrays(obstacles,
                                                                 (xmin, xmax, ymin, ymax))
    has_obstacles = bool(obstacles)
    open_left, open_right = open_sides(cfg)
    is_open = open_left or open_right or bool(s.sources)
    mass_of_fluid = np.array(s.mass_of_fluid) if s.mass_of_fluid else np.zeros(1)
    rho0_of_fluid = np.array([f.rho0 for f in cfg.fluids])
    mass_in = 0.0
    mass_out = 0.0
    box_x = (-math.inf if open_left else xmin, math.inf if open_right else xmax)
    module = get_scenario(cfg.scenario)
    buffers = module.buffers(cfg, s.h) if hasattr(module, "buffers") else None
    scale = max(xmax - xmin, ymax - ymin)
    beta = cfg.walls.beta
    h, dt = s.h, s.dt
    search = NeighborSearch(make_grid(xmin, xmax, ymin, ymax, h), h, len(p))
    vmax2 = (h / dt) ** 2
    max_ratio = cfg.stability.max_density_ratio
    save_every = cfg.time.save_every
    xref = xmin if gx <= 0 else xmax
    yref = ymin if gy <= 0 else ymax
    max_growth = cfg.stability.max_energy_growth
    energy_every = cfg.stability.energy_every
    check_energy = (max_growth is not None and not cfg.forcing.time_dependent
                    and not is_open)
    kappa, mu = ph.kappa, ph.mu
    e_limit = math.nan  # set from the first configuration's energy
    tick = max(1, s.n_steps // 100)
    status, reason, n_frames, max_nb = "ok", "", 0, 0
    pending = ""
    step = 0
    scratch: dict[str, np.ndarray] = {}
    vol_buf, dev_buf = np.empty(len(p)), np.empty(len(p))
    for step in range(s.n_steps + 1):
        if step > 0:
            for src in s.sources:  # the rows that became due during the last step
                before = src.mass_emitted
                emit(src, p, dt, mass_of_fluid, rho0_of_fluid)
                mass_in += src.mass_emitted - before
        _reorder(p, search.sort(p.x, p.y), scratch)
        n = search.n_finite  # slots with a (finite) particle come first
        offsets, ids = search.build(p.x, p.y, p.mass, p.rho)  # + rho^n (Eq. 2)
        x, y, u, v = p.x[:n], p.y[:n], p.u[:n], p.v[:n]
        mass, rho, rho0, fixed = p.mass[:n], p.rho[:n], p.rho0[:n], p.fixed[:n]
        p.rho[n:] = np.nan
        max_nb = max(max_nb, search.max_count)
        vol, dev = vol_buf[:n], dev_buf[:n]  # m/rho, rho - rho0 (for the forces)
        if particle_factors(mass, rho, rho0, max_ratio, vol, dev) and not pending:
            with np.errstate(all="ignore"):
                worst = float(np.max(rho / rho0))  # NaN if any ratio is NaN
            pending = f"density: max rho/rho0 = {worst:.4g} > {max_ratio:g}"
        if (not pending and n and check_energy
                and (step % energy_every == 0 or step == s.n_steps)):
            e = total_energy(x, y, u, v, mass, rho, rho0, kappa, gx, gy, xref, yref)
            if math.isnan(e_limit):
                e_limit = max_growth * e0 if (e0 := e) > 0 else math.inf
            elif e > e_limit:
                pending = (f"energy: total energy {e:.4g} J m-1 > {max_growth:g} x "
                           f"initial ({e0:.4g})")
        last = step == s.n_steps or bool(pending)
        if sink is not None and (step % save_every == 0 or last):
            sink.write_frame(step, step * dt, p.in_id_order(),
                             g=external_acceleration(cfg, step * dt), flux=(mass_in, mass_out))
            n_frames += 1
        if progress is not None and (step % tick == 0 or last):
            progress(step, s.n_steps)
        if pending:
            status, reason = "unstable", pending
            break
        if step == s.n_steps:
            break
        gxt, gyt = external_acceleration(cfg, step * dt)
        fx, fy = p.fx[:n], p.fy[:n]
        pair_forces(x, y, u, v, vol, dev, rho, fixed, h, kappa, mu, gxt, gyt, offsets, ids, fx,
                    fy)
        if buffers is not None:
            apply_buffers(x, y, u, v, fx, fy, rho, fixed, *buffers)
        if circle or has_obstacles:
            semi_implicit_euler(x, y, u, v, fx, fy, rho, fixed, dt)
            if circle:
                reflect_circle(x, y, u, v, fixed, r_max, beta)
            else:
                reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta,
                                    open_left, open_right)
            if has_obstacles:
                reflect_obstacles(x, y, u, v, fixed, ob_discs, ob_verts, ob_offsets,
                                  ob_exposed, beta, scale)
                if not circle:  # a reflection off an obstacle may cross a wall
                    reflect_walls_sides(x, y, u, v, fixed, xmin, xmax, ymin, ymax, beta,
                                        open_left, open_right)
            n_nan, n_out, n_fast = _count_violations(x, y, u, v, box_x[0], box_x[1], ymin,
                                                     ymax, vmax2)
        else:  # the same operations, one pass
            n_nan, n_out, n_fast = _advance_in_box(x, y, u, v, fx, fy, rho, fixed, dt, xmin,
                                                   xmax, ymin, ymax, beta, open_left,
                                                   open_right, vmax2)
        if circle and not n_nan:
            n_out += count_outside(x, y, r_max)
        if has_obstacles and not n_nan:
            n_out += count_inside_moving(x, y, fixed, ob_discs, ob_verts, ob_offsets)
        if (open_left or open_right) and not n_nan:
            mass_out += remove_outflow(x, y, u, v, p.active[:n], fixed, xmin, xmax, h,
                                       open_left, open_right, mass)
        if n_nan:
            pending = f"nonfinite: {n_nan} particle(s) with NaN/inf position or velocity"
        elif n_out:
            pending = (f"outside: {n_out} particle(s) outside the domain (or inside an "
                       f"obstacle) after reflection")
        elif n_fast:
            pending = f"cfl: {n_fast} particle(s) with |v| dt > h"
    restored = p.in_id_order()
    for name in restored.__dataclass_fields__:
        setattr(p, name, getattr(restored, name))
    return RunResult(status, step, reason, n_frames, _time.perf_counter() - t0, max_nb)


def text_progress(stream=sys.stderr) -> Callable[[int, int], None]:
    """A progress callback printing a line every 10% (for logs, non-TTY)."""
    state = {"next": 0, "t0": _time.perf_counter()}

    def report(step: int, n_steps: int) -> None:
        pct = 100 * step // max(n_steps, 1)
        if pct >= state["next"] or step == n_steps:
            el = _time.perf_counter() - state["t0"]
            print(f"sphlab: step {step}/{n_steps} ({pct}%), {el:.1f} s", file=stream, flush=True)
            state["next"] = pct - pct % 10 + 10

    return report

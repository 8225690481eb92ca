"""The time loop over a resolved :class:`~sphlab.plan.RunPlan`: output schedule, stability
checks, progress, stopping between steps.

One step (seed Eq. 1-8), for n = 0, 1, ...:
  [sources emit] -> bins + neighbour lists of x^n -> rho^n (Eq. 2, or its number-density
  form: ``plan.density``) -> [frame n saved: x^n,
  v^n, rho^n] -> f^n (Eq. 3-4) -> v^{n+1}, x^{n+1} (Eq. 5-6) -> walls (Eq. 7-8) -> checks.
So a saved frame holds a configuration and its own density, and frame n+1 follows from
frame n by exactly one application of the equations when save_every = 1.

A run becomes ``unstable`` (and stops, with the file still written) at the first step
where a position or velocity is not finite (``nonfinite``), a particle is outside the box
after the reflection (``outside``), a particle would move more than h in one step, which
breaks the neighbour search (``cfl``: |v| dt > h), some rho/rho0 exceeds
``stability.max_density_ratio`` (``density``: particles collapsing onto each other), or
the total energy E (kinetic + potential in g + internal energy of the equation of state,
see :func:`sphlab.kernels.total_energy`), checked every ``stability.energy_every`` steps,
exceeds ``stability.max_energy_growth`` times its initial value (``energy``: in a closed
box with beta <= 1 and mu >= 0 the energy of the continuous system can only decay, so
growth is a numerical instability). The energy is checked right after the density of
every ``energy_every``-th configuration and of the last one, so an energy instability is
caught up to energy_every - 1 steps late, possibly as one of the other kinds.

A run is ``stopped`` when ``stop()`` turns true; it is asked at the top of every step,
where the :class:`RunState` is complete (a checkpoint taken there continues bit for bit).
"""

from __future__ import annotations

import math
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sphlab.boundaries.open import apply_buffers, apply_source_buffer, remove_outflow
from sphlab.boundaries.sources import Source, emit
from sphlab.codepaths import forces_path
from sphlab.kernels import permute_moving, permute_state, total_energy
from sphlab.neighbors import PACK, NeighborSearch
from sphlab.particles import STATE_FIELDS, Particles
from sphlab.physics import pair_forces, particle_factors
from sphlab.plan import RunPlan
from sphlab.steps import (DENSITY_ONLY, ENDED_DENSITY, ENDED_REDO,
                          ENDED_VIOLATION, FROM_FORCES, FROM_TOP, run_steps)


class FrameSink(Protocol):
    """Takes the frames of a run; ``serial`` (by record slot: the particle numbers of
    :attr:`RunState.serial`) is passed only by a run with sources."""

    def write_frame(self, step: int, t: float, particles: Particles,
                    g: tuple[float, float] = ..., flux: tuple[float, float] = ...,
                    serial: np.ndarray = ...) -> None: ...


@dataclass
class RunState:
    """Everything the next step depends on, besides the plan: the particle arrays in the
    order the kernels sum in (bin order), the sources' counters, the fluxes, the energy
    reference, and where the loop is. ``frame_written`` marks a state taken after the
    sort and frame of ``step`` (a finished run being extended)."""

    particles: Particles
    sources: list[Source]
    step: int = 0
    mass_in: float = 0.0
    mass_out: float = 0.0
    e0: float = math.nan  # total energy of the first configuration
    max_neighbors: int = 0
    n_frames: int = 0
    wall_seconds: float = 0.0  # spent by earlier parts of this run (before a resume)
    frame_written: bool = False
    # a run with sources refills the slots that particles left: serial[k] numbers the
    # particle in record slot k (initial ones by slot, emitted ones on from next_serial
    # in order of emission), so that particles sharing a slot can be told apart; None
    # for a run without sources (a slot then holds one particle all run long)
    serial: np.ndarray | None = None
    next_serial: int = 0
    scratch: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class RunResult:
    status: str  # "ok", "unstable" or "stopped"
    step: int  # last step computed (the failing one when unstable, the next when stopped)
    reason: str  # "" when ok
    n_frames: int
    wall_seconds: float
    max_neighbors: int


def initial_state(plan: RunPlan) -> RunState:
    """The state before step 0: a copy of the plan's particles and fresh sources (and,
    with sources, the particles' serial numbers: each initial particle its slot's)."""
    s = RunState(particles=plan.particles.copy(), sources=plan.new_sources())
    if plan.sources:
        s.serial, s.next_serial = initial_serials(s.particles)
    return s


def initial_serials(p: Particles) -> tuple[np.ndarray, int]:
    """(serial by record slot, the next serial) of particles before any emission: the
    slot's own number for an occupied slot, -1 for an empty one."""
    occupied = np.zeros(len(p), dtype=bool)
    occupied[p.id] = p.active != 0
    serial = np.where(occupied, np.arange(len(p)), -1).astype(np.int64)
    return serial, int(serial.max(initial=-1)) + 1


def run(plan: RunPlan, sink: FrameSink | None = None, *, state: RunState | None = None,
        progress: Callable[[int, int], None] | None = None,
        stop: Callable[[], bool] | None = None,
        checkpoint: Callable[[RunState, float], None] | None = None,
        compiled: bool | None = None) -> RunResult:
    """Run ``plan`` from ``state`` (default: the initial state); frames go to ``sink``.

    progress(step, n_steps) is called about every 1 % of the run. ``stop()`` is asked at
    the top of every step; when true the run returns ``stopped`` there. A stop whose
    value only a signal handler changes (``stop.signal_driven``, as
    :class:`sphlab.signals.StopFlag`) cannot change while compiled code runs, so it is
    asked at the top of each stretch of compiled steps instead, at most about
    STRETCH_SECONDS apart. ``checkpoint`` is called with the state at the top of a step
    and the wall seconds of this call so far, every ``plan.checkpoint_every`` seconds
    (checked where ``stop`` is asked). ``state`` is advanced in place.

    compiled: run the steps between frames in one compiled call
    (:func:`sphlab.steps.run_steps`; the same bits) where the plan allows it
    (:func:`compiled_steps`); None (default): where it allows it; False: never.
    """
    t0 = _time.perf_counter()
    s = state if state is not None else initial_state(plan)
    p, chk, n_steps = s.particles, plan.checks, plan.n_steps
    search = NeighborSearch(plan.grid, plan.h, len(p))
    blocks = forces_path() == "blocks"  # the same bits either way; measured per CPU
    tick, next_checkpoint = max(1, n_steps // 100), _next_checkpoint(plan, t0)

    def framed(step: int, last: bool) -> bool:  # a frame is saved at this step
        return step % plan.save_every == 0 or last

    def lined(step: int, last: bool) -> bool:  # progress is called at this step
        return step % tick == 0 or last

    vol_buf, dev_buf = np.empty(len(p)), np.empty(len(p))
    # fields that hold one value for every particle and keep it (no sources, no outflow):
    # the reorder leaves them in place
    uniform = not plan.sources and not plan.boundary.is_open and _uniform_fields(p)
    fast = (compiled is not False and compiled_steps(plan)
            and _Stretches(plan, search, uniform, blocks, vol_buf, dev_buf,
                           per_step=stop is not None
                           and not getattr(stop, "signal_driven", False)))
    pending, step, redo = "", s.step, -1
    while True:
        resumed_mid, s.frame_written = s.frame_written, False  # sorted, frame already saved
        if not resumed_mid:
            if not pending and step != redo:  # a complete state: the place to stop or to
                # checkpoint (a step handed back by a stretch was asked at its top already)
                s.step = step
                if stop is not None and stop():
                    return _result(s, "stopped", step, "stopped by a signal", t0)
                if checkpoint is not None and _time.perf_counter() >= next_checkpoint:
                    checkpoint(s, _time.perf_counter() - t0)
                    next_checkpoint = _next_checkpoint(plan, _time.perf_counter())
            _emit(plan, s, step)
        if fast and not resumed_mid and not pending and step != redo:
            shown = framed(step, step == n_steps) or lined(step, step == n_steps)
            if shown:  # its density, then its frame and progress line here
                code = fast.density_only(s, step)
                if code == ENDED_DENSITY:
                    if sink is not None and framed(step, step == n_steps):
                        _write_frame(plan, s, sink, step)
                    if progress is not None and lined(step, step == n_steps):
                        progress(step, n_steps)
                    if step == n_steps:
                        break
            if not shown or code == ENDED_DENSITY:
                code, step, counts = fast.steps(s, step, _next_shown(plan, step, tick),
                                                skip_density=shown)
                if code == ENDED_VIOLATION:
                    pending = _violation_text(*counts)
                elif code == ENDED_REDO:  # from its top, by the loop below
                    redo = step
                continue
            # ENDED_REDO: this step needs what the loop below does (a check fired, a
            # buffer must grow); its state is complete, in bin order
        _reorder(p, search.sort(p.x, p.y), s.scratch, uniform)
        n = search.n_finite  # slots with a (finite) particle come first
        offsets, ids = plan.density(search, p.x, p.y, p.mass, p.rho)  # + rho^n (Eq. 2)
        x, y, u, v = p.x[:n], p.y[:n], p.u[:n], p.v[:n]
        mass, rho, rho0, fixed = p.mass[:n], p.rho[:n], p.rho0[:n], p.fixed[:n]
        p.rho[n:] = np.nan
        s.max_neighbors = max(s.max_neighbors, search.max_count)
        vol, dev = vol_buf[:n], dev_buf[:n]  # m/rho, rho - rho0 (for the forces)
        too_dense = _density_check(plan, mass, rho, rho0, vol, dev)
        pending = pending or too_dense
        if not pending and n and chk.energy and (step % chk.energy_every == 0
                                                 or step == n_steps):
            pending = _energy_check(plan, s, x, y, u, v, mass, rho, rho0)
        last = step == n_steps or bool(pending)
        if sink is not None and framed(step, last) and not resumed_mid:
            _write_frame(plan, s, sink, step)
        if progress is not None and lined(step, last):
            progress(step, n_steps)
        if last:
            break
        gxt, gyt = plan.forcing.at(step * plan.dt)
        fx, fy = p.fx[:n], p.fy[:n]
        pair_forces(x, y, u, v, vol, dev, rho, fixed, plan.h, plan.kappa, plan.mu, gxt, gyt,
                    offsets, ids, fx, fy, blocks)
        if plan.buffers is not None:
            apply_buffers(x, y, u, v, fx, fy, rho, fixed, *plan.buffers)
        for src in plan.sources:
            if src.buffer > 0:
                apply_source_buffer(x, y, u, v, fx, fy, fixed, src.x0, src.y0, src.x1,
                                    src.y1, src.u, src.v, src.buffer)
        counts = plan.advance(x, y, u, v, fx, fy, rho, fixed, chk.vmax2)
        if plan.boundary.is_open and not counts[0]:
            b = plan.boundary
            s.mass_out += remove_outflow(x, y, u, v, p.active[:n], fixed, b.xmin, b.xmax,
                                         plan.h, b.open_left, b.open_right, mass)
        pending = _violation_text(*counts)  # the bad configuration is saved next step
        step += 1
    return _result(s, "unstable" if pending else "ok", step, pending, t0)


def compiled_steps(plan: RunPlan) -> bool:
    """Whether :func:`sphlab.steps.run_steps` can run this plan's steps: a closed
    rectangular box without obstacles, sources or buffers."""
    b = plan.boundary
    return (not plan.sources and plan.buffers is None and not b.is_open
            and b.kind != "circle" and plan.obstacles is None
            and plan.density_name in ("seed", "number_density"))


def _next_shown(plan: RunPlan, step: int, tick: int) -> int:
    """The first step after ``step`` with a frame or a progress line (or the last)."""
    after = step + 1
    return min(plan.n_steps, -(-after // plan.save_every) * plan.save_every,
               -(-after // tick) * tick)


def _write_frame(plan: RunPlan, s: RunState, sink: FrameSink, step: int) -> None:
    extra = {} if s.serial is None else {"serial": s.serial}
    sink.write_frame(step, step * plan.dt, s.particles.in_id_order(),
                     g=plan.forcing.at(step * plan.dt), flux=(s.mass_in, s.mass_out),
                     **extra)
    s.n_frames += 1


STRETCH_SECONDS = 0.2  # the longest stretch of compiled steps between two stop questions


class _Stretches:
    """Stretches of compiled steps (:func:`sphlab.steps.run_steps`) on a run's state and
    search: the arrays passed as they are at each call, the roles that the call changed
    (reorder buffers, the search's regions) put back after it."""

    def __init__(self, plan: RunPlan, search: NeighborSearch, uniform: bool, blocks: bool,
                 vol: np.ndarray, dev: np.ndarray, per_step: bool):
        b, g, chk = plan.boundary, plan.grid, plan.checks
        self.plan, self.search, self.uniform, self.vol, self.dev = plan, search, uniform, vol, dev
        self.per_step = per_step  # one step a stretch: stop() is asked at every step
        self.names = MOVING if uniform else STATE_FIELDS
        self.number_density = plan.density_name == "number_density"
        self.ones = np.ones(len(plan.particles) if self.number_density else 0)
        gx, gy = plan.forcing.gravity
        self.checks = (float(chk.max_density_ratio), bool(chk.energy), int(chk.energy_every),
                       float(chk.max_energy_growth))
        self.energy_ref = (float(gx), float(gy), float(chk.xref), float(chk.yref))
        self.physics = (float(plan.h), float(plan.kappa), float(plan.mu), bool(blocks),
                        float(plan.dt), float(b.xmin), float(b.xmax), float(b.ymin),
                        float(b.ymax), float(b.beta), bool(b.open_left), bool(b.open_right),
                        float(chk.vmax2))
        self.grid = (float(g.xmin), float(g.ymax), float(g.dx), float(g.dy), int(g.nx),
                     int(g.ny), int(g.n_bins))
        self.last = (0, 0)  # the finite particles and list entries of the last search
        self.seconds_a_step = 0.0

    def density_only(self, s: RunState, step: int) -> int:
        return self._call(s, DENSITY_ONLY, step, step)[0]

    def steps(self, s: RunState, step: int, end: int, skip_density: bool):
        """Steps from ``step`` (from its forces if ``skip_density``) to the top of ``end``
        at most; returns (code, the step where it ended, the advance's counts)."""
        if self.per_step:
            end = step + 1
        elif self.seconds_a_step > 0:
            end = min(end, step + max(1, int(STRETCH_SECONDS / self.seconds_a_step)))
        else:
            end = step + 1  # the first stretch measures a step
        t = _time.perf_counter()
        code, at, counts = self._call(s, FROM_FORCES if skip_density else FROM_TOP, step,
                                      end)
        if at > step:
            self.seconds_a_step = (_time.perf_counter() - t) / (at - step)
        return code, at, counts

    def _call(self, s: RunState, begin: int, step: int, end: int):
        plan, se, p = self.plan, self.search, s.particles
        state = tuple(getattr(p, name) for name in STATE_FIELDS)
        spare = []
        for name, a in zip(STATE_FIELDS, state):
            b = s.scratch.get(name) if name in self.names else a
            if b is None or b.shape != a.shape:
                b = s.scratch[name] = np.empty_like(a)
            spare.append(b)
        n_g = max(end, step + 1) - step  # g(t) of each step that may take its forces
        if plan.forcing.time_dependent:
            g = np.array([plan.forcing.at(k * plan.dt) for k in range(step, step + n_g)],
                         dtype=np.float64).reshape(n_g, 2)
            gx, gy = np.ascontiguousarray(g[:, 0]), np.ascontiguousarray(g[:, 1])
        else:
            g0 = plan.forcing.at(0.0)
            gx, gy = np.full(n_g, g0[0]), np.full(n_g, g0[1])
        xmin, ymax, dx, dy, nx, ny, n_bins = self.grid
        (code, at, n, total, most, e0, n_nan, n_out, n_fast, state, spare, region,
         next_region) = run_steps(
            step, end, begin, plan.n_steps, self.last[0], self.last[1], state, tuple(spare),
            self.uniform, p.rho, p.fx, p.fy, self.vol, self.dev, gx, gy,
            se.table, xmin, ymax, dx, dy, nx, ny, n_bins, se.bins,
            se.rmin if se.table else se.base, se.rmax if se.table else se.base, se.base,
            se.keys if se.table else se.bins, se.bin_start, se.order, se.sorted_bins,
            se.offsets, se.region, se.next_region, se.chunk_end, se.gapped, se.ids,
            PACK[se.path], self.number_density, self.ones, *self.checks, s.e0,
            *self.energy_ref, *self.physics)
        for name, a, b in zip(STATE_FIELDS, state, spare):
            setattr(p, name, a)
            if name in self.names:
                s.scratch[name] = b
        se.region, se.next_region = region, next_region
        se.n_finite, se.max_count = int(n), int(most)
        self.last = (int(n), int(total))
        s.e0 = float(e0)
        s.max_neighbors = max(s.max_neighbors, int(most))
        if se.region[-1] > se.gapped.shape[0]:  # the next lists' regions outgrew their
            se._set_regions(np.diff(se.region))  # buffer (ENDED_GROW, or a step handed back)
        return code, int(at), (int(n_nan), int(n_out), int(n_fast))


def _emit(plan: RunPlan, s: RunState, step: int) -> None:
    """The source rows that became due during the last step."""
    if step == 0:
        return
    for src in s.sources:
        before = src.mass_emitted
        filled = emit(src, s.particles, plan.dt, plan.mass_of_fluid, plan.rho0_of_fluid)
        s.mass_in += src.mass_emitted - before
        if s.serial is not None and filled.size:
            s.serial[s.particles.id[filled]] = s.next_serial + np.arange(filled.size)
            s.next_serial += int(filled.size)


def _density_check(plan, mass, rho, rho0, vol, dev) -> str:
    """The per-particle factors of Eq. 3-4 and the density limit ('' when within it)."""
    limit = plan.checks.max_density_ratio
    if not particle_factors(mass, rho, rho0, limit, vol, dev):
        return ""
    with np.errstate(all="ignore"):
        worst = float(np.max(rho / rho0))  # NaN if any ratio is NaN
    return f"density: max rho/rho0 = {worst:.4g} > {limit:g}"


def _energy_check(plan, s: RunState, x, y, u, v, mass, rho, rho0) -> str:
    chk = plan.checks
    gx, gy = plan.forcing.gravity
    e = total_energy(x, y, u, v, mass, rho, rho0, plan.kappa, gx, gy, chk.xref, chk.yref)
    if math.isnan(s.e0):
        s.e0 = e
        return ""
    limit = chk.max_energy_growth * s.e0 if s.e0 > 0 else math.inf
    if e > limit:
        return (f"energy: total energy {e:.4g} J m-1 > {chk.max_energy_growth:g} x "
                f"initial ({s.e0:.4g})")
    return ""


def _violation_text(n_nan: int, n_out: int, n_fast: int) -> str:
    if n_nan:
        return f"nonfinite: {n_nan} particle(s) with NaN/inf position or velocity"
    if n_out:
        return (f"outside: {n_out} particle(s) outside the domain (or inside an obstacle) "
                "after reflection")
    if n_fast:
        return f"cfl: {n_fast} particle(s) with |v| dt > h"
    return ""


def _next_checkpoint(plan: RunPlan, now: float) -> float:
    return now + plan.checkpoint_every if plan.checkpoint_every else math.inf


def _result(s: RunState, status: str, step: int, reason: str, t0: float) -> RunResult:
    return RunResult(status, step, reason, s.n_frames,
                     s.wall_seconds + _time.perf_counter() - t0, s.max_neighbors)


MOVING = ("x", "y", "u", "v", "id")  # the STATE_FIELDS that differ between particles
# in any run; the others may hold one value for all (_uniform_fields)


def _uniform_fields(p: Particles) -> bool:
    """Whether every STATE_FIELDS field but MOVING holds the same bits for every particle
    (one fluid, one mass, no fixed particles, every slot active)."""
    for name in STATE_FIELDS:
        if name in MOVING:
            continue
        a = getattr(p, name)
        bits = a.view(np.uint8).reshape(a.shape[0], -1)
        if a.shape[0] and not np.all(bits == bits[0]):
            return False
    return True


def _reorder(p: Particles, order: np.ndarray, scratch: dict[str, np.ndarray],
             uniform: bool = False) -> None:
    """Put the state arrays in bin order, new[i] = old[order[i]] (buffers are swapped);
    uniform: only MOVING (the others hold one value for every particle, which a
    permutation leaves as it is)."""
    names = MOVING if uniform else STATE_FIELDS
    old = [getattr(p, name) for name in names]
    new = [scratch.get(name) for name in names]
    for i, (a, b) in enumerate(zip(old, new)):
        if b is None or b.shape != a.shape:
            new[i] = np.empty_like(a)
    (permute_moving if uniform else permute_state)(order, *old, *new)
    for name, a, b in zip(names, old, new):
        setattr(p, name, b)
        scratch[name] = a


def text_progress(stream=None) -> Callable[[int, int], None]:
    """A progress callback printing a line every 10% (for logs, non-TTY) to ``stream``
    (None: sys.stderr as it is at each line)."""
    state = {"next": 0, "t0": _time.perf_counter()}

    def report(step: int, n_steps: int) -> None:
        pct = 100 * step // max(n_steps, 1)
        if pct >= state["next"] or step == n_steps:
            el = _time.perf_counter() - state["t0"]
            print(f"sphlab: step {step}/{n_steps} ({pct}%), {el:.1f} s since the start",
                  file=stream or sys.stderr, flush=True)
            state["next"] = pct - pct % 10 + 10

    return report

"""The time loop's steps in one compiled call, for a closed rectangular box without
obstacles, sources or buffers.

:func:`run_steps` does, step after step, what one pass of the loop in
:mod:`sphlab.simulation` does (seed Eq. 1-8): bins and the counting sort, the reorder
into bin order, the neighbour lists with rho^n (Eq. 2, or its number-density form), the
per-particle factors and the density check, the energy check, the forces (Eq. 3-4) and
the advance with the walls and the per-particle checks (Eq. 5-8). It calls the same
kernels, in the same order, on the same arrays, so the state it leaves is the same, bit
for bit; what it saves is the interpreter and the calls between the kernels (measured in
docs/performance.md).

It returns where the Python loop has something to do, and says why (the ``ENDED_*``
codes): at the top of ``step_end`` (the next frame, progress line, stop question or
checkpoint: the loop chooses it); after the density of a step when only that was asked
(``begin = DENSITY_ONLY``: the loop saves a frame there and goes on with
``begin = FROM_FORCES``); where the loop must take over: a check fired (density or
energy) or a buffer of the search must grow (``ENDED_REDO``: the state is that of the
top of the step, in bin order, and the loop does the whole step itself: the sort of
arrays already in bin order is the identity); and after a step whose advance counted bad
particles (``ENDED_VIOLATION``, at the top of the next step) or whose lists need larger
regions next time (``ENDED_GROW``, likewise).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sphlab.grid import bin_index, counting_sort, table_sort
from sphlab.kernels import advance_in_box, permute_moving, permute_state, total_energy
from sphlab.neighbors import _close_gaps, _collect_neighbors
from sphlab.physics import pair_forces, particle_factors, scale_by_mass



def _start_threading_layer() -> None:
    """Start numba's threading layer, as a parallel kernel loaded from the cache does from
    its reload hook (numba.core.typed_passes._reload_parfors). run_steps is not parallel
    itself and its cached code holds its callees' parallel loops, but numba records their
    hook with it only when it compiled them in the same process: loaded first, before any
    parallel kernel, it would be linked before the layer's symbols exist (LLVM aborts the
    process: "Symbol not found: allocate_sched"). With OpenMP this starts no thread."""
    from numba.np.ufunc.parallel import _launch_threads

    _launch_threads()


_start_threading_layer()

# where run_steps begins: the top of step0, its density only, or its forces
FROM_TOP, DENSITY_ONLY, FROM_FORCES = 0, 1, 2
# why it returned
ENDED_AT_END, ENDED_DENSITY, ENDED_REDO, ENDED_VIOLATION, ENDED_GROW = range(5)
SLACK = 1.25  # the regions of the next search: each chunk's total x SLACK + 64


@njit(cache=True)
def run_steps(step0, step_end, begin, n_steps, n_finite, n_total, state, spare, uniform,
              rho, fx, fy, vol, dev, gx, gy,
              table, xmin, ymax, dx, dy, nx, ny, n_bins, bins, rmin, rmax, base, keys,
              bin_start, order, sorted_bins, offsets, region, next_region, chunk_end,
              gapped, ids, pack, number_density, ones,
              max_ratio, energy, energy_every, max_growth, e0, egx, egy, xref, yref,
              h, kappa, mu, blocks, dt, bxmin, bxmax, bymin, bymax, beta, open_left,
              open_right, vmax2):
    """Steps step0 .. step_end - 1 (see the module docstring for where it stops).

    state, spare: the STATE_FIELDS arrays (x, y, u, v, mass, rho0, fluid, fixed, id,
    active) and their reorder buffers; uniform: only x, y, u, v and id are reordered
    (:func:`sphlab.simulation._uniform_fields`). gx, gy: the external acceleration of
    each step from step0 (the forcing g(t)); egx, egy: the gravity of the energy check.
    The search's arrays are those of :class:`sphlab.neighbors.NeighborSearch`; n_bins,
    table: its grid's bins and whether it sorts over the table of bins near the
    particles. Returns (code, step, n_finite, total, max_count, e0, n_nan, n_out,
    n_fast, state, spare, region, next_region): ``step`` where it ended (see the codes),
    the finite particles and list entries of the last search, the largest neighbour
    count of its searches (0: none), the energy reference, the advance's counts (of a
    violation), and the arrays in their new roles.
    """
    most = 0
    n = n_finite  # of the last search: the forces of step0 (begin = FROM_FORCES) use it
    total = n_total
    n_nan = n_out = n_fast = 0
    step = step0
    while step < step_end or (begin == DENSITY_ONLY and step == step0):
        x, y, u, v, mass, rho0, fluid, fixed, id_, active = state
        if not (begin == FROM_FORCES and step == step0):
            # bins (Eq. 1) and the stable counting sort: NeighborSearch.sort
            bin_index(x, y, xmin, ymax, dx, dy, nx, ny, bins)
            if table:
                size = table_sort(bins, nx, ny, rmin, rmax, base, keys, bin_start, order,
                                  sorted_bins)
                if size < 0:  # the particles spread: the loop grows the table
                    return (ENDED_REDO, step, n, total, most, e0, 0, 0, 0, state, spare,
                            region, next_region)
                n = bin_start[size]
            else:
                counting_sort(bins, n_bins + 1, bin_start, order, sorted_bins)
                n = bin_start[n_bins]
            # the reorder into bin order: simulation._reorder
            sx, sy, su, sv, smass, srho0, sfluid, sfixed, sid, sactive = spare
            if uniform:
                permute_moving(order, x, y, u, v, id_, sx, sy, su, sv, sid)
                state = (sx, sy, su, sv, mass, rho0, fluid, fixed, sid, active)
                spare = (x, y, u, v, smass, srho0, sfluid, sfixed, id_, sactive)
            else:
                permute_state(order, x, y, u, v, mass, rho0, fluid, fixed, id_, active,
                              sx, sy, su, sv, smass, srho0, sfluid, sfixed, sid, sactive)
                state, spare = spare, state
            x, y, u, v, mass, rho0, fluid, fixed, id_, active = state
            # the lists and rho^n (Eq. 2): NeighborSearch.build via plan.density
            masses = ones if number_density else mass
            count = _collect_neighbors(x[:n], y[:n], h, sorted_bins[:n], nx, ny, base,
                                       bin_start, region, gapped, chunk_end,
                                       offsets[:n + 1], masses[:n], rho[:n], pack)
            full = False
            for c in range(chunk_end.shape[0]):
                full = full or chunk_end[c] < 0
            if full or ids.shape[0] < gapped.shape[0]:  # the loop grows the buffers
                return (ENDED_REDO, step, n, total, most, e0, 0, 0, 0, state, spare,
                        region, next_region)
            total = _close_gaps(region, chunk_end, gapped, offsets[:n + 1], ids,
                                next_region, SLACK)
            region, next_region = next_region, region
            if number_density:
                scale_by_mass(mass[:n], rho[:n])
            rho[n:] = np.nan
            most = max(most, count)
            # the factors of Eq. 3-4 and the checks: simulation._density_check and
            # _energy_check; when one fires, the loop does this step again and reports it
            if particle_factors(mass[:n], rho[:n], rho0[:n], max_ratio, vol[:n], dev[:n]):
                return (ENDED_REDO, step, n, total, most, e0, 0, 0, 0, state, spare,
                        region, next_region)
            if n and energy and (step % energy_every == 0 or step == n_steps):
                e = total_energy(x[:n], y[:n], u[:n], v[:n], mass[:n], rho[:n], rho0[:n],
                                 kappa, egx, egy, xref, yref)
                if math.isnan(e0):
                    e0 = e
                elif e > (max_growth * e0 if e0 > 0 else math.inf):
                    return (ENDED_REDO, step, n, total, most, e0, 0, 0, 0, state, spare,
                            region, next_region)
            if begin == DENSITY_ONLY:
                return (ENDED_DENSITY, step, n, total, most, e0, 0, 0, 0, state, spare,
                        region, next_region)
        # f^n (Eq. 3-4), then v^{n+1}, x^{n+1} and the walls (Eq. 5-8)
        k = step - step0
        pair_forces(x[:n], y[:n], u[:n], v[:n], vol[:n], dev[:n], rho[:n], fixed[:n], h,
                    kappa, mu, gx[k], gy[k], offsets[:n + 1], ids[:total], fx[:n], fy[:n],
                    blocks)
        n_nan, n_out, n_fast = advance_in_box(x[:n], y[:n], u[:n], v[:n], fx[:n], fy[:n],
                                              rho[:n], fixed[:n], dt, bxmin, bxmax, bymin,
                                              bymax, beta, open_left, open_right, vmax2)
        step += 1
        if n_nan or n_out or n_fast:
            return (ENDED_VIOLATION, step, n, total, most, e0, n_nan, n_out, n_fast, state,
                    spare, region, next_region)
        if region[region.shape[0] - 1] > gapped.shape[0]:
            return (ENDED_GROW, step, n, total, most, e0, 0, 0, 0, state, spare, region,
                    next_region)
    return (ENDED_AT_END, step, n, total, most, e0, 0, 0, 0, state, spare, region,
            next_region)

"""The time loop's own kernels: the per-particle checks, the one-pass advance in a box,
the reorder into bin order and the total energy. Free @njit functions on arrays, as in
:mod:`sphlab.physics`; the loop (:mod:`sphlab.simulation`) and the plan
(:mod:`sphlab.plan`) call them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sphlab.boundaries.walls import reflect_1d
from sphlab.integrate import euler_update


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
def count_violations(x, y, u, v, xmin, xmax, ymin, ymax, vmax2):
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
def advance_in_box(x, y, u, v, fx, fy, rho, fixed, dt, xmin, xmax, ymin, ymax, beta,
                    open_left, open_right, vmax2):
    """Seed Eq. 5-6, then the walls of Eq. 7-8 (left/right side possibly open), then the
    checks of :func:`count_violations`, in one pass: the same operations per particle as
    semi_implicit_euler, reflect_walls_sides and count_violations in turn (for a box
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


@njit(parallel=True, cache=True)
def permute_state(order, x, y, u, v, mass, rho0, fluid, fixed, id_, active,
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


@njit(parallel=True, cache=True)
def permute_moving(order, x, y, u, v, id_, ox, oy, ou, ov, oid):
    """o<field>[i] = <field>[order[i]] for x, y, u, v and id, one pass: the reorder of a
    run whose other STATE_FIELDS hold one value for every particle (a permutation leaves
    them as they are)."""
    for ii in prange(order.shape[0]):
        i = np.uint64(ii)
        k = np.uint64(order[i])
        ox[i] = x[k]
        oy[i] = y[k]
        ou[i] = u[k]
        ov[i] = v[k]
        oid[i] = id_[k]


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

"""Density (seed Eq. 2, or the number-density form) and forces (seed Eq. 3-4) as gather
kernels on neighbour lists.

Each particle sums over its own neighbour list, in the list's order, so there are no
write races and the result is bit-identical for any number of threads.
Units (2D, per unit depth): positions m, velocities m s-1, masses kg m-1, so rho
(mass per unit depth over area) is kg m-3; f is a force density, rho dv/dt (N m-3).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sphlab.simd import FORCE_LANES, force_block4

# Unsigned indices in the loops: numba skips the negative-index wrap-around per access.
_U1 = np.uint64(1)
_ULANES = np.uint64(FORCE_LANES)


@njit(cache=True)
def density_constants(h):
    """(c_self, c_pair) = (4 / (pi h^2), 4 / (pi h^8)), the factors of seed Eq. 2."""
    h2 = h * h
    return 4.0 / (math.pi * h2), 4.0 / (math.pi * h2 * h2 * h2 * h2)


# Inlined at numba level into the kernels that call it (as a called function it made
# the one-pass advance 2x slower). numba's cache does not see edits here from callers
# in other modules: clear the __pycache__ directories after changing it.
@njit(cache=True, inline="always")
def density_pair(m_j, h2, r2):
    """One neighbour's term of the Eq. 2 sum, m_j (h^2 - r_kj^2)^3 (before c_pair)."""
    z = h2 - r2
    return m_j * z * z * z


@njit(parallel=True, cache=True)
def compute_density(x, y, mass, h, offsets, ids, rho):
    """Seed Eq. 2, per-particle masses, with the self term:

        rho_k = 4 m_k / (pi h^2) + 4 / (pi h^8) * sum_j m_j (h^2 - r_kj^2)^3

    x, y, mass: (N,); offsets (N+1,), ids: neighbour lists; writes rho (N,). The run loop
    gets the same values (same terms, same order) from the neighbour search itself
    (:meth:`sphlab.neighbors.NeighborSearch.build` with masses).
    """
    h2 = h * h
    c_self, c_pair = density_constants(h)
    for kk in prange(x.shape[0]):
        k = np.uint64(kk)
        s = 0.0
        xk = x[k]
        yk = y[k]
        for p in range(np.uint64(offsets[k]), np.uint64(offsets[k + _U1])):
            j = np.uint64(ids[p])
            dx = xk - x[j]
            dy = yk - y[j]
            s += density_pair(mass[j], h2, dx * dx + dy * dy)
        rho[k] = c_self * mass[k] + c_pair * s


@njit(parallel=True, cache=True)
def scale_by_mass(mass, rho):
    """The number-density formulation (Hu & Adams 2006, J. Comput. Phys. 213; Solenthaler &
    Pajarola 2008) from the kernel number density:

        rho_k = m_k [4 / (pi h^2) + 4 / (pi h^8) sum_j (h^2 - r_kj^2)^3] = m_k n_k

    given n_k in ``rho`` (seed Eq. 2 summed with unit masses, e.g. by the neighbour search);
    multiplies rho (N,) by mass (N,) in place (kg m-3). With equal masses it is seed Eq. 2
    to round-off; across an interface of two fluids rho_k depends on the particle's own
    mass only, not on its neighbours'.
    """
    for kk in prange(rho.shape[0]):
        k = np.uint64(kk)
        rho[k] = mass[k] * rho[k]


@njit(parallel=True, cache=True)
def particle_factors(mass, rho, rho0, max_ratio, vol, dev):
    """The per-particle factors of seed Eq. 3-4, vol_k = m_k / rho_k and
    dev_k = rho_k - rho0_k (written to vol and dev), in one pass that also counts, for the
    density check, the particles whose rho_k / rho0_k is not <= max_ratio (a NaN counts).
    An integer count: the same for any number of threads."""
    n_over = 0
    for kk in prange(rho.shape[0]):
        k = np.uint64(kk)
        vol[k] = mass[k] / rho[k]
        dev[k] = rho[k] - rho0[k]
        n_over += not rho[k] / rho0[k] <= max_ratio
    return n_over


@njit(parallel=True, cache=True)
def pair_forces(x, y, u, v, vol, dev, rho, fixed, h, kappa, mu, gx, gy, offsets, ids, fx,
                fy, blocks=False):
    """Seed Eq. 3-4: f_k = rho_k g_ext + sum_j f_kj, with q = r_kj / h and

        f_kj = m_j / (pi h^4 rho_j) (1 - q) [ 15 kappa (rho_k + rho_j - rho0_k - rho0_j)
               (1 - q) / q (x_k - x_j) - 40 mu (v_k - v_j) ]

    given the per-particle factors vol_j = m_j / rho_j and dev_j = rho_j - rho0_j of
    :func:`particle_factors`, so a pair costs one square root and one division.
    Coincident particles (r = 0) contribute no pressure term (the viscous term stays).
    Fixed particles get f = 0 (they never move). Writes fx, fy (N,), force density
    (N m-3; rho times acceleration).

    blocks: take the list four neighbours at a time (:func:`sphlab.simd.force_block4`:
    one vector square root and division for four pairs) instead of one by one; the same
    operations and sums, so the same bits (which is faster on a CPU is measured:
    :func:`sphlab.codepaths.forces_path`).
    """
    n = x.shape[0]
    c0 = 1.0 / (math.pi * h ** 4)
    inv_h = 1.0 / h
    c_p = 15.0 * kappa
    c_v = 40.0 * mu
    for kk in prange(n):
        k = np.uint64(kk)
        if fixed[k]:
            fx[k] = 0.0
            fy[k] = 0.0
            continue
        xk = x[k]
        yk = y[k]
        uk = u[k]
        vk = v[k]
        dk = dev[k]
        sx = 0.0
        sy = 0.0
        if blocks:
            p = np.uint64(offsets[k])
            end = np.uint64(offsets[k + _U1])
            while p < end:
                sx, sy = force_block4(x, y, u, v, vol, dev, ids, p, min(end - p, _ULANES), xk,
                                      yk, uk, vk, dk, inv_h, h, c_p, c_v, sx, sy)
                p += _ULANES
            fx[k] = rho[k] * gx + c0 * sx
            fy[k] = rho[k] * gy + c0 * sy
            continue
        for p in range(np.uint64(offsets[k]), np.uint64(offsets[k + _U1])):
            j = np.uint64(ids[p])
            dx = xk - x[j]
            dy = yk - y[j]
            r = math.sqrt(dx * dx + dy * dy)
            omq = 1.0 - r * inv_h
            w = vol[j] * omq
            if r > 0.0:
                wp = c_p * (dk + dev[j]) * omq * h / r  # (1 - q) / q = (1 - q) h / r
                sx += w * (wp * dx - c_v * (uk - u[j]))
                sy += w * (wp * dy - c_v * (vk - v[j]))
            else:
                sx += w * (-c_v * (uk - u[j]))
                sy += w * (-c_v * (vk - v[j]))
        fx[k] = rho[k] * gx + c0 * sx
        fy[k] = rho[k] * gy + c0 * sy

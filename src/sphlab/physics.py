"""Density (seed Eq. 2) and forces (seed Eq. 3-4) as gather kernels on neighbour lists.

Each particle sums over its own neighbour list, in the list's order, so there are no
write races and the result is bit-identical for any number of threads.
Units (2D, per unit depth): positions m, velocities m s-1, masses kg m-1, so rho
(mass per unit depth over area) is kg m-3; f is a force density, rho dv/dt (N m-3).
"""

from __future__ import annotations

import math

from numba import njit, prange


@njit(parallel=True, cache=True)
def compute_density(x, y, mass, h, offsets, ids, rho):
    """Seed Eq. 2, per-particle masses, with the self term:

        rho_k = 4 m_k / (pi h^2) + 4 / (pi h^8) * sum_j m_j (h^2 - r_kj^2)^3

    x, y, mass: (N,); offsets (N+1,), ids: neighbour lists; writes rho (N,).
    """
    h2 = h * h
    c_self = 4.0 / (math.pi * h2)
    c_pair = 4.0 / (math.pi * h2 * h2 * h2 * h2)
    for k in prange(x.shape[0]):
        s = 0.0
        xk = x[k]
        yk = y[k]
        for p in range(offsets[k], offsets[k + 1]):
            j = ids[p]
            dx = xk - x[j]
            dy = yk - y[j]
            z = h2 - (dx * dx + dy * dy)
            s += mass[j] * z * z * z
        rho[k] = c_self * mass[k] + c_pair * s


@njit(parallel=True, cache=True)
def compute_forces(x, y, u, v, mass, rho, rho0, fixed, h, kappa, mu, gx, gy, offsets, ids,
                   fx, fy):
    """Seed Eq. 3-4: f_k = rho_k g_ext + sum_j f_kj, with q = r_kj / h and

        f_kj = m_j / (pi h^4 rho_j) (1 - q) [ 15 kappa (rho_k + rho_j - rho0_k - rho0_j)
               (1 - q) / q (x_k - x_j) - 40 mu (v_k - v_j) ]

    Coincident particles (r = 0) contribute no pressure term (the viscous term stays).
    Fixed particles get f = 0 (they never move). Writes fx, fy (N,), force density
    (N m-3 in 3D terms; rho times acceleration).
    """
    c0 = 1.0 / (math.pi * h ** 4)
    for k in prange(x.shape[0]):
        if fixed[k]:
            fx[k] = 0.0
            fy[k] = 0.0
            continue
        xk = x[k]
        yk = y[k]
        uk = u[k]
        vk = v[k]
        rk = rho[k]
        r0k = rho0[k]
        sx = 0.0
        sy = 0.0
        for p in range(offsets[k], offsets[k + 1]):
            j = ids[p]
            dx = xk - x[j]
            dy = yk - y[j]
            r = math.sqrt(dx * dx + dy * dy)
            q = r / h
            w = mass[j] * c0 / rho[j] * (1.0 - q)
            if r > 0.0:
                wp = 15.0 * kappa * (rk + rho[j] - r0k - rho0[j]) * (1.0 - q) / q
                sx += w * (wp * dx - 40.0 * mu * (uk - u[j]))
                sy += w * (wp * dy - 40.0 * mu * (vk - v[j]))
            else:
                sx += w * (-40.0 * mu * (uk - u[j]))
                sy += w * (-40.0 * mu * (vk - v[j]))
        fx[k] = rk * gx + sx
        fy[k] = rk * gy + sy

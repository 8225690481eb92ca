"""A straightforward vectorised numpy/scipy implementation of the same step (the baseline).

cKDTree pair search (r <= h, then the strict r < h of the method), pair arrays and
np.bincount scatter sums: Eq. 2, Eq. 3-4, Eq. 5-6 and Eq. 7-8, nothing else.
"""

import numpy as np
from scipy.spatial import cKDTree


def step(x, y, u, v, m, rho0, h, kappa, mu, g, beta, dt, box):
    """One step from (x, y, u, v); returns the new (x, y, u, v) and rho of the old state."""
    n = x.size
    pairs = cKDTree(np.column_stack([x, y])).query_pairs(h, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    dx = x[i] - x[j]
    dy = y[i] - y[j]
    r2 = dx * dx + dy * dy
    keep = r2 < h * h
    i, j, dx, dy, r2 = i[keep], j[keep], dx[keep], dy[keep], r2[keep]
    w = (h * h - r2) ** 3
    rho = 4 * m / (np.pi * h**2) + 4 / (np.pi * h**8) * (
        np.bincount(i, w * m[j], n) + np.bincount(j, w * m[i], n))
    r = np.sqrt(r2)
    q = r / h
    with np.errstate(divide="ignore", invalid="ignore"):
        press = np.where(r > 0, 15 * kappa * (rho[i] + rho[j] - rho0[i] - rho0[j]) * (1 - q) / q,
                         0.0)
    du = u[i] - u[j]
    dv = v[i] - v[j]
    ci = m[j] / (np.pi * h**4 * rho[j]) * (1 - q)  # on i from j
    cj = m[i] / (np.pi * h**4 * rho[i]) * (1 - q)  # on j from i
    fx = rho * g[0] + np.bincount(i, ci * (press * dx - 40 * mu * du), n) \
        + np.bincount(j, cj * (-press * dx + 40 * mu * du), n)
    fy = rho * g[1] + np.bincount(i, ci * (press * dy - 40 * mu * dv), n) \
        + np.bincount(j, cj * (-press * dy + 40 * mu * dv), n)
    u = u + dt * fx / rho
    v = v + dt * fy / rho
    x = x + dt * u
    y = y + dt * v
    for pos, vel, lo, hi in ((x, u, box[0], box[1]), (y, v, box[2], box[3])):
        low, high = pos < lo, pos > hi
        pos[low] = 2 * lo - pos[low]
        pos[high] = 2 * hi - pos[high]
        vel[low | high] *= -beta
    return x, y, u, v, rho

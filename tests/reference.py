"""An independent, deliberately simple implementation of the seed method (Eq. 2-8).

All pairs, pure numpy, no bins: the oracle the fast kernels are tested against.
"""

import numpy as np


def density(x, y, m, h):
    """Eq. 2 with all pairs: rho_k = 4 m_k/(pi h^2) + 4/(pi h^8) sum_{j != k, r < h} m_j (h^2 - r^2)^3."""
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    r2 = dx**2 + dy**2
    near = r2 < h * h
    np.fill_diagonal(near, False)
    w = np.where(near, (h * h - r2) ** 3, 0.0)
    return 4 * m / (np.pi * h**2) + 4 / (np.pi * h**8) * (w * m[None, :]).sum(axis=1)


def number_density(x, y, m, h):
    """The number-density form with all pairs: rho_k = m_k [4/(pi h^2) + 4/(pi h^8)
    sum_{j != k, r < h} (h^2 - r^2)^3] (Hu & Adams 2006)."""
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    r2 = dx**2 + dy**2
    near = r2 < h * h
    np.fill_diagonal(near, False)
    w = np.where(near, (h * h - r2) ** 3, 0.0)
    return m * (4 / (np.pi * h**2) + 4 / (np.pi * h**8) * w.sum(axis=1))


DENSITY = {"seed": density, "number_density": number_density}


def forces(x, y, u, v, m, rho, rho0, h, kappa, mu, g, fixed=None):
    """Eq. 3-4 with all pairs; returns (fx, fy) force densities (0 on fixed particles)."""
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    r = np.sqrt(dx**2 + dy**2)
    near = r < h
    np.fill_diagonal(near, False)
    q = r / h
    base = np.where(near, m[None, :] / (np.pi * h**4 * rho[None, :]) * (1 - q), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        press = 15 * kappa * (rho[:, None] + rho[None, :] - rho0[:, None] - rho0[None, :]) \
            * (1 - q) / q
    press = np.where(near & (r > 0), press, 0.0)
    du = u[:, None] - u[None, :]
    dv = v[:, None] - v[None, :]
    fx = rho * g[0] + (base * (press * dx - 40 * mu * du)).sum(axis=1)
    fy = rho * g[1] + (base * (press * dy - 40 * mu * dv)).sum(axis=1)
    if fixed is not None:
        fx = np.where(fixed, 0.0, fx)
        fy = np.where(fixed, 0.0, fy)
    return fx, fy


def reflect(x, u, lo, hi, beta):
    """Eq. 7-8 along one axis."""
    x = x.copy()
    u = u.copy()
    below = x < lo
    above = x > hi
    x[below] = 2 * lo - x[below]
    u[below] = -beta * u[below]
    x[above] = 2 * hi - x[above]
    u[above] = -beta * u[above]
    return x, u


def step(x, y, u, v, m, rho0, h, kappa, mu, g, beta, dt, box, fixed=None, formulation="seed"):
    """One whole step: Eq. 2 (or its number-density form) -> Eq. 3-4 -> Eq. 5-6 -> Eq. 7-8.
    Returns (x, y, u, v, rho^n)."""
    rho = DENSITY[formulation](x, y, m, h)
    fx, fy = forces(x, y, u, v, m, rho, rho0, h, kappa, mu, g, fixed)
    moving = np.ones(x.size, bool) if fixed is None else ~fixed.astype(bool)
    u1 = np.where(moving, u + dt * fx / rho, u)
    v1 = np.where(moving, v + dt * fy / rho, v)
    x1 = np.where(moving, x + dt * u1, x)
    y1 = np.where(moving, y + dt * v1, y)
    xr, ur = reflect(x1, u1, box[0], box[1], beta)
    yr, vr = reflect(y1, v1, box[2], box[3], beta)
    x1 = np.where(moving, xr, x1)
    u1 = np.where(moving, ur, u1)
    y1 = np.where(moving, yr, y1)
    v1 = np.where(moving, vr, v1)
    return x1, y1, u1, v1, rho


def brute_force_neighbors(x, y, h: float) -> list[np.ndarray]:
    """Reference: for each k, the sorted ids j != k with ||x_k - x_j|| < h (all pairs)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    close = r2 < h * h
    np.fill_diagonal(close, False)
    return [np.flatnonzero(row) for row in close]

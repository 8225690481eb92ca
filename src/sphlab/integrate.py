"""Semi-implicit (symplectic) Euler time stepping (seed Eq. 5-6) and the default dt."""

from __future__ import annotations

import math

from numba import njit, prange


# Inlined at numba level into the kernels that call it (as a called function it made
# the one-pass advance 2x slower). numba's cache does not see edits here from callers
# in other modules: clear the __pycache__ directories after changing it.
@njit(cache=True, inline="always")
def euler_update(x, y, u, v, fx, fy, rho, dt):
    """Seed Eq. 5-6 for one particle: returns (x, y, u, v) at n+1 from those at n,

        v^{n+1} = v^n + dt f_k / rho_k,    x^{n+1} = x^n + dt v^{n+1}
    """
    u = u + dt * fx / rho
    v = v + dt * fy / rho
    return x + dt * u, y + dt * v, u, v


@njit(parallel=True, cache=True)
def semi_implicit_euler(x, y, u, v, fx, fy, rho, fixed, dt):
    """Seed Eq. 5-6 (:func:`euler_update`), in place, on moving particles."""
    for k in prange(x.shape[0]):
        if fixed[k]:
            continue
        x[k], y[k], u[k], v[k] = euler_update(x[k], y[k], u[k], v[k], fx[k], fy[k], rho[k], dt)


def default_dt(h: float, kappa: float, mu: float, rho0_min: float, g: float,
               height: float, cfl: float = 0.25) -> float:
    """CFL-type default time step (s).

        dt = cfl * min( h / (c + v_ref),  rho0_min h^2 / (10 mu),  sqrt(h / |g|) )

    with the sound speed c = sqrt(kappa) of p = kappa (rho - rho0) and the free-fall
    speed v_ref = sqrt(2 |g| height) over the box height. The viscous bound comes from
    the rate of the pairwise viscous term, about 10 mu / (rho h^2) for a lattice with
    spacing h/2 (its neighbour sum of m_j (1 - q) 40 / (pi h^4 rho_j)).
    """
    c = math.sqrt(kappa)
    v_ref = math.sqrt(2.0 * abs(g) * height)
    bounds = [h / (c + v_ref)]
    if mu > 0:
        bounds.append(rho0_min * h * h / (10.0 * mu))
    if g != 0:
        bounds.append(math.sqrt(h / abs(g)))
    return cfl * min(bounds)

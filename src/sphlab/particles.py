"""The particle container and the registry of per-particle variables (units, long_name).

Particles are held as a struct of contiguous arrays (what the numba kernels want);
:meth:`Particles.as_structured` exposes the same data as one numpy structured array.
During a run the arrays are kept in bin order for memory locality (the simulation
reorders the STATE_FIELDS every step);
``id`` remembers each particle's place in the run record (:meth:`in_id_order`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: name -> (dtype, units, long_name, standard_name or None); per-particle state. x and y
#: have no CF standard name: projection_x_coordinate would be a map projection's
VARIABLES: dict[str, tuple[str, str, str, str | None]] = {
    "x": ("f8", "m", "particle x position", None),
    "y": ("f8", "m", "particle y position", None),
    "u": ("f8", "m s-1", "particle x velocity", None),
    "v": ("f8", "m s-1", "particle y velocity", None),
    "rho": ("f8", "kg m-3", "SPH density of the configuration (seed Eq. 2)", None),
    "fx": ("f8", "N m-3", "force density along x (seed Eq. 3)", None),
    "fy": ("f8", "N m-3", "force density along y (seed Eq. 3)", None),
    "mass": ("f8", "kg m-1", "particle mass per unit depth", None),
    "rho0": ("f8", "kg m-3", "rest density of the particle's fluid", None),
    "fluid": ("i4", "1", "fluid id (index into the run's fluids)", None),
    "fixed": ("i1", "1", "1 for a fixed (never moving) particle, else 0", None),
    "id": ("i8", "1", "particle id (its index in the run record)", None),
    "active": ("i1", "1", "1 while the particle slot holds a particle, else 0", None),
}

#: the long_name of rho in a record, by density formulation (``physics.density``)
RHO_LONG_NAME = {
    "seed": VARIABLES["rho"][2],
    "number_density": "SPH density of the configuration (number-density form of seed "
                      "Eq. 2: rho_k = m_k n_k, n_k the kernel sum with unit masses)",
}

#: fields carried from step to step (rho, fx, fy are recomputed every step)
STATE_FIELDS = ("x", "y", "u", "v", "mass", "rho0", "fluid", "fixed", "id", "active")




@dataclass
class Particles:
    """N particles as contiguous float64/int arrays (one per field of VARIABLES)."""

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    rho: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    mass: np.ndarray
    rho0: np.ndarray
    fluid: np.ndarray
    fixed: np.ndarray
    id: np.ndarray
    active: np.ndarray

    @classmethod
    def create(cls, x, y, *, u=None, v=None, mass=None, rho0=1000.0, fluid=0,
               fixed=False) -> Particles:
        """Particles at positions (x, y) with optional velocities and per-particle data."""
        x = np.array(x, dtype=np.float64).reshape(-1)
        y = np.array(y, dtype=np.float64).reshape(-1)
        if x.shape != y.shape:
            raise ValueError(f"x has {x.size} entries but y has {y.size}")
        n = x.size

        def full(value, dtype):
            arr = np.empty(n, dtype=dtype)
            arr[:] = 0 if value is None else value
            return arr

        return cls(
            x=x, y=y, u=full(u, np.float64), v=full(v, np.float64),
            rho=np.zeros(n), fx=np.zeros(n), fy=np.zeros(n),
            mass=full(mass, np.float64), rho0=full(rho0, np.float64),
            fluid=full(fluid, np.int32), fixed=full(fixed, np.bool_),
            id=np.arange(n, dtype=np.int64), active=np.ones(n, dtype=np.int8),
        )

    def __len__(self) -> int:
        return self.x.shape[0]

    def as_structured(self) -> np.ndarray:
        """A copy of all fields as one numpy structured array of shape (N,)."""
        dtype = [(name, np.dtype(getattr(self, name).dtype)) for name in VARIABLES]
        out = np.empty(len(self), dtype=dtype)
        for name in VARIABLES:
            out[name] = getattr(self, name)
        return out

    def in_id_order(self) -> Particles:
        """A copy with particle k at index id[k] (the run record's order)."""
        inv = np.empty_like(self.id)
        inv[self.id] = np.arange(self.id.size)
        return Particles(**{name: getattr(self, name)[inv] for name in VARIABLES})

    def copy(self) -> Particles:
        return Particles(**{name: getattr(self, name).copy() for name in VARIABLES})

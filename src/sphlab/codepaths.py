"""The forces' code path on this CPU, by measurement: :func:`sphlab.physics.pair_forces`
one neighbour at a time (``pairs``) or four (``blocks``, one vector square root and
division for four pairs). Both give the same bits; which is faster depends on the CPU
(docs/performance.md), so it is measured once per CPU and cached
(:func:`sphlab.calibrate.choose`; override ``SPHLAB_FORCES=blocks|pairs|auto``). The
search's path is chosen the same way (:func:`sphlab.neighbors.search_path`).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from sphlab.calibrate import choose, setting, time_paths
from sphlab.neighbors import NeighborSearch, calibration_lattice
from sphlab.physics import pair_forces

FORCES_ENV = "SPHLAB_FORCES"
FORCE_PATHS = ("blocks", "pairs")  # pair_forces(..., blocks=True) or (..., blocks=False)


def check_forces_setting() -> None:
    """Raise ValueError, naming SPHLAB_FORCES, if it is set to neither blocks, pairs nor
    auto."""
    setting(FORCES_ENV, FORCE_PATHS)


def forces_path() -> str:
    """The way :func:`sphlab.physics.pair_forces` takes a list by default, one of
    FORCE_PATHS: SPHLAB_FORCES if set to one of them, else the faster on this CPU,
    measured once by :func:`calibrate_forces` and cached (:func:`sphlab.calibrate.choose`)."""
    return choose("forces", FORCE_PATHS, calibrate_forces, FORCES_ENV)


def calibrate_forces(n: int = 20000, rounds: int = 9, calls: int = 3) -> dict:
    """Time :func:`sphlab.physics.pair_forces` on both paths (FORCE_PATHS) on the same
    disordered lattice as :func:`sphlab.neighbors.calibrate_search` (about n particles, the default
    h = 1.3 spacings, random velocities), one thread, interleaved rounds, best of each;
    about 0.1 s. Returns {"choice": the faster path, "<path>_s": its best seconds a call,
    ...}."""
    x, y, h, grid = calibration_lattice(n)
    search = NeighborSearch(grid, h, x.size)  # lists in bin order, as a run has them
    order = search.sort(x, y)
    x, y = x[order], y[order]
    offsets, ids = (a.copy() for a in search.build(x, y))
    rng = np.random.default_rng(16)
    u, v = rng.uniform(-0.1, 0.1, (2, x.size))
    rho = rng.uniform(990.0, 1010.0, x.size)
    vol, dev = 1.0 / rho, rho - 1000.0
    fixed = np.zeros(x.size, dtype=np.bool_)
    fx, fy = np.empty(x.size), np.empty(x.size)
    args = (x, y, u, v, vol, dev, rho, fixed, h, 1000.0, 1.0, 0.0, -9.81, offsets, ids, fx,
            fy)
    for path in FORCE_PATHS:  # compile or load, and warm up
        for _ in range(calls):
            pair_forces(*args, path == "blocks")
    timed = {path: partial(pair_forces, *args, path == "blocks") for path in FORCE_PATHS}
    return {**time_paths(timed, rounds, calls), "n": int(x.size)}

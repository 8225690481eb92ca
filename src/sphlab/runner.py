"""Config -> simulation -> run record: the one call behind ``sphlab run``."""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

from sphlab import __version__, provenance
from sphlab.config import SimConfig
from sphlab.io import RunWriter
from sphlab.config import _to_plain as _plain
from sphlab.scenarios import all_obstacles, boundary_kind, hashing_box, open_sides
from sphlab.simulation import RunResult, RunSetup, run, setup


def run_attributes(cfg: SimConfig, s: RunSetup, command: str | None = None) -> dict:
    """Global attributes of a run record: CF metadata and every parameter."""
    box = hashing_box(cfg)
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    attrs = {
        "Conventions": "CF-1.11",
        "featureType": "trajectory",
        "title": f"sphlab {cfg.scenario} run (2D SPH, seed method)",
        "institution": "sphlab",
        "source": f"sphlab {__version__}: 2D smoothed particle hydrodynamics, spatially hashed",
        "history": f"{now} created by {command or 'sphlab'}",
        "references": "Bindel, D., SPH notes (CS 5220, Cornell); Martin & Moyce (1952), "
        "doi:10.1098/rsta.1952.0006",
        "comment": "Each frame holds positions, velocities and the density of that "
        "configuration (seed Eq. 2); frame n+1 follows from frame n by the seed's "
        "Eq. 1-8 applied save_every times.",
        "sphlab_version": __version__,
        "scenario": cfg.scenario,
        "kappa": cfg.physics.kappa,
        "mu": cfg.physics.mu,
        "beta": cfg.walls.beta,
        "h": s.h,
        "spacing": s.spacing,
        "dt": s.dt,
        "dt_rule": "given" if cfg.time.dt is not None else f"default_dt(cfl={cfg.time.cfl})",
        "t_end": cfg.time.t_end,
        "n_steps": s.n_steps,
        "save_every": cfg.time.save_every,
        "g": list(cfg.physics.gravity),
        "domain": list(box),
        "boundary": boundary_kind(cfg),
        "N": len(s.particles),
        "mass_rule": cfg.particles.mass,
        "mass_scale": list(s.mass_scale),
        "fluid_names": ",".join(f.name for f in cfg.fluids),
        "fluid_rho0": [f.rho0 for f in cfg.fluids],
        "fluid_area": list(s.fluid_area),
        "max_density_ratio": cfg.stability.max_density_ratio,
        "energy_check": ("off (time-dependent forcing)" if cfg.forcing.time_dependent
                         else "off (sources or open boundaries)"
                         if s.sources or any(open_sides(cfg))
                         else "off" if cfg.stability.max_energy_growth is None
                         else f"on (max growth {cfg.stability.max_energy_growth:g}, every "
                              f"{cfg.stability.energy_every} steps)"),
        "config": cfg.to_yaml(),
        "obstacles": json.dumps([{k: v for k, v in _plain(ob).items() if v is not None}
                                 for ob in all_obstacles(cfg)]),
        "open_sides": ",".join(side for side, on in zip(("left", "right"), open_sides(cfg))
                               if on) or "none",
        "n_capacity": len(s.particles),
        "n_initial": s.n_initial or len(s.particles),
        "forcing": json.dumps(cfg.to_dict()["forcing"]),
        "status": "running",
        "unstable_step": -1,
        "unstable_reason": "",
    }
    for key, value in cfg.to_dict()[cfg.scenario].items():
        attrs[f"{cfg.scenario}_{key}"] = value
    attrs.update(provenance.run_provenance())  # versions, git commit, CPU, threads, date
    return attrs


def simulate(cfg: SimConfig, path: str | os.PathLike,
             progress: Callable[[int, int], None] | None = None,
             command: str | None = None) -> RunResult:
    """Run ``cfg`` and write its run record to ``path`` (atomically).

    An unstable run is still written, with ``status = "unstable"``; the result says so.
    """
    s = setup(cfg)
    attrs = run_attributes(cfg, s, command or " ".join(sys.argv))
    with RunWriter(Path(path), s.particles, attrs) as writer:
        result = run(cfg, writer, setup_=s, progress=progress)
        writer.set_attrs({
            "status": result.status,
            "unstable_step": result.step if result.status != "ok" else -1,
            "unstable_reason": result.reason,
            "max_neighbors": result.max_neighbors,
            "source_emitted": sum(src.n_emitted for src in s.sources),
            "source_skipped": sum(src.n_skipped for src in s.sources),
            "wall_seconds": round(result.wall_seconds, 3),
        })
        writer.close()
    return result

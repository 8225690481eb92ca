"""sphlab: 2D smoothed particle hydrodynamics on a spatially hashed domain.

Public API::

    import sphlab
    cfg = sphlab.load_config("config/scenarios/dam_break.yaml", ["physics.kappa=300"])
    result = sphlab.simulate(cfg, "run.nc")
    ds = sphlab.open_run("run.nc")
"""

__version__ = "0.1.0"

from sphlab.config import ConfigError, SimConfig, load_config  # noqa: E402
from sphlab import analysis, movie, plotting, report  # noqa: E402
from sphlab.io import open_run, summarize, write_csv, write_dataset  # noqa: E402
from sphlab.plotting import plot_snapshots  # noqa: E402
from sphlab.particles import Particles  # noqa: E402
from sphlab.runner import simulate  # noqa: E402
from sphlab.scenarios import scenario_names  # noqa: E402
from sphlab.simulation import RunResult, run, setup  # noqa: E402

__all__ = [
    "ConfigError",
    "Particles",
    "RunResult",
    "SimConfig",
    "__version__",
    "analysis",
    "movie",
    "plotting",
    "report",
    "load_config",
    "open_run",
    "plot_snapshots",
    "run",
    "scenario_names",
    "setup",
    "simulate",
    "summarize",
    "write_csv",
    "write_dataset",
]

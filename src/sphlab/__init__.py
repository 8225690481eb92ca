"""sphlab: 2D smoothed particle hydrodynamics on a spatially hashed domain.

Public API::

    import sphlab
    cfg = sphlab.load_config("config/scenarios/dam_break.yaml", ["physics.kappa=300"])
    result = sphlab.simulate(cfg, "run.nc")
    ds = sphlab.open_run("run.nc")
    sphlab.export_vtk("run.nc", "vtk/")       # ParaView / VisIt
    sphlab.run_provenance()                  # versions, commit, CPU, threads, date

Names are imported on first use (PEP 562), so ``import sphlab`` and the CLI start without
loading numba, xarray or matplotlib until a command needs them (``__version__`` too: it
reads the installed package's metadata).
"""

from __future__ import annotations

import importlib

# public name -> module it lives in (a module itself when the name is the module)
_PUBLIC = {
    "ConfigError": "sphlab.spec",
    "SimConfig": "sphlab.config",
    "load_config": "sphlab.load",
    "config_from_dict": "sphlab.load",
    "RunPlan": "sphlab.plan",
    "make_plan": "sphlab.plan",
    "extend": "sphlab.runner",
    "analysis": "sphlab.analysis",
    "export_vtk": "sphlab.export",
    "markdown_to_pdf": "sphlab.pdf",
    "pdf": "sphlab.pdf",
    "provenance": "sphlab.provenance",
    "run_provenance": "sphlab.provenance",
    "movie": "sphlab.movie",
    "plotting": "sphlab.plotting",
    "report": "sphlab.report",
    "open_run": "sphlab.io",
    "summarize": "sphlab.io",
    "write_csv": "sphlab.io",
    "write_dataset": "sphlab.io",
    "plot_snapshots": "sphlab.plotting",
    "Particles": "sphlab.particles",
    "simulate": "sphlab.runner",
    "scenario_names": "sphlab.scenarios",
    "study": "sphlab.study",
    "RunResult": "sphlab.simulation",
    "run": "sphlab.simulation",
}

__all__ = sorted([*_PUBLIC, "__version__"])


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sphlab")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str):
    if name == "__version__":  # looked up on first use: importlib.metadata takes 0.1 s
        globals()[name] = value = _version()
        return value
    module_name = _PUBLIC.get(name)
    if module_name is None:
        raise AttributeError(f"module 'sphlab' has no attribute {name!r}")
    module = importlib.import_module(module_name)
    value = module if module_name == f"sphlab.{name}" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__

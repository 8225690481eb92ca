import json
import shlex
import sys

import pandas as pd
from snakemake.utils import Paramspace

RESULTS = config["results"]
SWEEPS = config["sweeps"]


def _grid_frame(sweep):
    grid = SWEEPS[sweep]["grid"]
    names = list(grid)
    index = pd.MultiIndex.from_product([grid[n]["values"] for n in names], names=names)
    return index.to_frame(index=False)


PARAMSPACES = {name: Paramspace(_grid_frame(name)) for name in SWEEPS}


wildcard_constraints:
    sweep="|".join(SWEEPS),
    point="[a-z][a-z0-9_]*~[^/]+(/[a-z][a-z0-9_]*~[^/]+)*",
    fmt="png|pdf",


def points(sweep):
    """The Paramspace paths of a sweep, e.g. kappa~100.0/mu~0.1."""
    return list(PARAMSPACES[sweep].instance_patterns)


def parse_point(point):
    """{name: value-string} of a Paramspace path."""
    return dict(part.split("~", 1) for part in point.split("/"))


def run_overrides(wildcards):
    """`--set key=value` arguments of one run: the sweep's fixed set, then its grid point."""
    sweep = SWEEPS[wildcards.sweep]
    values = parse_point(wildcards.point)
    sets = [f"{k}={json.dumps(v)}" for k, v in sweep["set"].items()]
    sets += [f"{sweep['grid'][n]['key']}={v}" for n, v in values.items()]
    return " ".join(f"--set {shlex.quote(s)}" for s in sets)


def run_files(sweep):
    return expand(f"{RESULTS}/runs/{sweep}/{{p}}.nc", p=points(sweep))


def analysis_files(sweep):
    return expand(f"{RESULTS}/analysis/{sweep}/{{p}}.nc", p=points(sweep))


def movie_points(sweep):
    chosen = SWEEPS[sweep]["movie"]
    return points(sweep) if chosen == "all" else list(chosen)


def validation_sweeps():
    return [s for s in SWEEPS if SWEEPS[s].get("validation", False)]


FIGURES = [
    "dam_break_snapshots",
    "energy_by_kappa",
    "energy_by_mu",
    "energy_by_beta",
    "wall_losses",
    "compressibility_by_kappa",
    "stability_map",
    "mixing_index",
    "mixing_com",
    "mixing_snapshots",
    "validation_front",
    "validation_height",
    "validation_error",
    "circle_snapshots",
    "circle_energy",
    "showcase_snapshots",
    "open_snapshots",
    "open_population",
]


def study_outputs():
    out = [f"{RESULTS}/analysis/summary.csv", f"{RESULTS}/report/report.md"]
    out += expand(f"{RESULTS}/figures/{{f}}.{{fmt}}", f=FIGURES, fmt=["png", "pdf"])
    for sweep in SWEEPS:
        out.append(f"{RESULTS}/analysis/{sweep}/sweep.nc")
        out += expand(
            f"{RESULTS}/movies/{sweep}/{{p}}.{{ext}}",
            p=movie_points(sweep),
            ext=["mp4", "gif"],
        )
        if SWEEPS[sweep].get("validation", False):
            out += expand(
                f"{RESULTS}/figures/validation_error/{sweep}/{{p}}.png", p=points(sweep)
            )
    return out

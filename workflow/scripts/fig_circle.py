"""fig_circle rule: snapshots, energy and max radius of the circular-domain runs."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import xarray as xr  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting
out = Path(sm.output[0]).parent
labels = [p.replace("~", " = ") for p in sm.params.points]
analyses = []
for path in sm.input.analyses:
    with xr.open_dataset(path, decode_times=False) as an:
        analyses.append(an.load())
runs = [sphlab.open_run(p).load() for p in sm.input.runs]
t_end = max(float(r["time"].values[-1]) for r in runs)
P.save(P.snapshot_grid(runs, labels, [0.0, t_end / 6, t_end / 3, t_end], color_by="speed"),
       [out / "circle_snapshots.png", out / "circle_snapshots.pdf"])
P.save(P.circle_curves(analyses, labels), [out / "circle_energy.png", out / "circle_energy.pdf"])

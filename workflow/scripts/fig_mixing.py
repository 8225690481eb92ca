"""fig_mixing rule: mixing index, centre-of-mass heights, snapshots by fluid."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting

import xarray as xr  # noqa: E402

out = Path(sm.output[0]).parent
labels = [p.replace("layout~", "").replace("/rho_heavy~", ", heavy rho0 = ")
          for p in sm.params.points]
analyses = []
for path in sm.input.analyses:
    with xr.open_dataset(path, decode_times=False) as an:
        analyses.append(an.load())
P.save(P.mixing_curves(analyses, labels), [out / "mixing_index.png", out / "mixing_index.pdf"])
P.save(P.com_curves(analyses, labels), [out / "mixing_com.png", out / "mixing_com.pdf"])
runs = [sphlab.open_run(p).load() for p in sm.input.runs]
t_end = max(float(r["time"].values[-1]) for r in runs)
times = [0.0, t_end / 4, t_end / 2, t_end]
P.save(P.snapshot_grid(runs, labels, times),
       [out / "mixing_snapshots.png", out / "mixing_snapshots.pdf"])

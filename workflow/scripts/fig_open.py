"""fig_open rule: snapshots and population / flux curves of the jet and tunnel runs."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting
out = Path(sm.output[0]).parent
labels = [lab.replace("~", " = ") for lab in sm.params.labels]
runs = [sphlab.open_run(p).load() for p in sm.input.runs]
for run, lab in zip(runs, labels):
    print(lab, run.attrs["status"], int(run["n_active"].values[-1]))
t_end = max(float(r["time"].values[-1]) for r in runs)
P.save(P.snapshot_grid(runs, labels, [0.0, t_end / 3, t_end], color_by="speed"),
       [out / "open_snapshots.png", out / "open_snapshots.pdf"])
P.save(P.population_curves(runs, labels), [out / "open_population.png",
                                           out / "open_population.pdf"])

"""fig_showcase rule: snapshot grid of the showcase runs, coloured by fluid."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting
labels = [p.replace("shake~", "shake A = ") + " m/s2" for p in sm.params.points]
runs = [sphlab.open_run(p).load() for p in sm.input.runs]
t_end = max(float(r["time"].values[-1]) for r in runs)
P.save(P.snapshot_grid(runs, labels, [0.0, t_end / 4, t_end / 2, t_end]), list(sm.output))

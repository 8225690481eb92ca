"""fig_stability_map rule."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting

import pandas as pd  # noqa: E402

table = pd.read_csv(sm.input[0])
fig = P.stability_map(table, h=float(table["h"].iloc[0]), dt=float(table["dt"].iloc[0]))
P.save(fig, list(sm.output))

"""fig_dam_break_snapshots rule."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting

with sphlab.open_run(sm.input.run) as ds:
    for path in sm.output:
        P.plot_snapshots(ds, sm.params.times, path, color_by="speed")

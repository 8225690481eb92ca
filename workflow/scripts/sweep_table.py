"""sweep_table rule: per-run analyses -> tidy CSV + one Dataset with swept dims."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

redirect(snakemake)  # noqa: F821
sm = snakemake  # noqa: F821
table, stacked = sphlab.analysis.sweep_outputs(
    list(sm.input), list(sm.params.points), list(sm.params.dims), sm.params.sweep)
sphlab.write_csv(table, sm.output.csv)
sphlab.write_dataset(stacked, sm.output.nc)
print(table.to_string())

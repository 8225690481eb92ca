"""analyse_<sweep> rules: each run record of one sweep -> its analysis time series
(netCDF); then the sweep's tidy CSV (one row per run) and one Dataset with the swept
parameters as dimensions."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
for run, out in zip(sm.input.runs, sm.output.analyses, strict=True):
    with sphlab.open_run(run) as ds:
        an = sphlab.analysis.analyse_run(ds.load())
    sphlab.write_dataset(an, out)
    print(f"analysed {run}: status {an.attrs.get('status')}", flush=True)
table, stacked = sphlab.analysis.sweep_outputs(
    list(sm.output.analyses), list(sm.params.points), list(sm.params.dims), sm.params.sweep,
    dict(sm.params.grid))
sphlab.write_csv(table, sm.output.csv)
sphlab.write_dataset(stacked, sm.output.nc)
print(table.to_string())

"""analyse_run rule: run record -> per-run analysis time series (netCDF)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

redirect(snakemake)  # noqa: F821
with sphlab.open_run(snakemake.input[0]) as ds:  # noqa: F821
    an = sphlab.analysis.analyse_run(ds.load())
sphlab.write_dataset(an, snakemake.output[0])  # noqa: F821
print(f"analysed {snakemake.input[0]}: status {an.attrs.get('status')}")  # noqa: F821

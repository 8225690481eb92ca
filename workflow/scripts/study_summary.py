"""study_summary rule: all sweep tables -> one CSV."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import pandas as pd  # noqa: E402

import sphlab  # noqa: E402

redirect(snakemake)  # noqa: F821
table = pd.concat([pd.read_csv(p) for p in snakemake.input], ignore_index=True)  # noqa: F821
sphlab.write_csv(table, snakemake.output[0])  # noqa: F821
print(table.to_string())

"""fig_validation_error_run rule: one run's error against the experiment."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting

import pandas as pd  # noqa: E402

pts = pd.read_csv(sm.input.points)
point = sm.wildcards.point
sub = pts[pts["point"] == point]
label = f"N = {int(sub['N'].iloc[0])}"
P.save(P.validation_errors(sub, {point: label}), [sm.output[0]])

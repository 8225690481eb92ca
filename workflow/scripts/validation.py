"""validation rule: resolution-series analyses vs Martin & Moyce (1952)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

redirect(snakemake)  # noqa: F821
sm = snakemake  # noqa: F821
summary, pts = sphlab.analysis.validate_against_experiment(
    list(sm.input.runs), list(sm.params.points), sm.input.surge, sm.input.height,
    sm.params.shift)
sphlab.write_csv(summary, sm.output.csv)
sphlab.write_csv(pts, sm.output.points)
print(summary.to_string())

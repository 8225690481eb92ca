"""figure rule: one figure of one sweep, drawn by the plotting function its kind names."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")

import sphlab  # noqa: E402
from sphlab.study import load_sweep_data  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
inputs = {name: sm.input[name] for name in sm.input.keys()}
data = load_sweep_data(sm.wildcards.sweep, sm.params.spec, inputs, sm.params.settings)
fig = getattr(sphlab.plotting, sm.params.draw)(data)
sphlab.plotting.save(fig, [sm.output.png, sm.output.pdf])
print(f"{sm.wildcards.sweep}/{sm.wildcards.figure}: {sm.params.draw}")

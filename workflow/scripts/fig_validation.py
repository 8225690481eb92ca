"""fig_validation rule: Z(T), H(tau) against Martin & Moyce; errors of the series."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
P = sphlab.plotting

import pandas as pd  # noqa: E402
import xarray as xr  # noqa: E402

out = Path(sm.output[0]).parent
analyses = []
for path in sm.input.analyses:
    with xr.open_dataset(path, decode_times=False) as an:
        analyses.append(an.load())
labels = [f"N = {int(an.attrs['N'])}" for an in analyses]
surge = sphlab.analysis.read_experiment(sm.input.surge)
height = sphlab.analysis.read_experiment(sm.input.height)
shift = sm.params.shift
P.save(P.validation_curves(analyses, labels, surge, shift, "front"),
       [out / "validation_front.png", out / "validation_front.pdf"])
P.save(P.validation_curves(analyses, labels, height, shift, "height"),
       [out / "validation_height.png", out / "validation_height.pdf"])
pts = pd.read_csv(sm.input.points)
P.save(P.validation_errors(pts, dict(zip(sm.params.points, labels))),
       [out / "validation_error.png", out / "validation_error.pdf"])

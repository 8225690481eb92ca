"""fig_sweep_curves rule: energy by kappa, mu, beta; wall losses; compressibility."""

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


def both(fig, name):
    P.save(fig, [out / f"{name}.png", out / f"{name}.pdf"])


with xr.open_dataset(sm.input.kappa_mu, decode_times=False) as km, xr.open_dataset(sm.input.beta, decode_times=False) as bs:
    km, bs = km.load(), bs.load()
both(P.energy_curves(km, "kappa", {"mu": sm.params.kappa_slice_mu}, "kappa"), "energy_by_kappa")
both(P.energy_curves(km, "mu", {"kappa": sm.params.mu_slice_kappa}, "mu"), "energy_by_mu")
both(P.energy_curves(bs, "beta", {}, "beta"), "energy_by_beta")
both(P.wall_losses(pd.read_csv(sm.input.beta_table)), "wall_losses")
both(P.compressibility_curves(km, "kappa", {"mu": sm.params.kappa_slice_mu}, "kappa"),
     "compressibility_by_kappa")

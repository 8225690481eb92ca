"""Figures from run records (xarray Datasets): particles, walls, units on every axis.

Colours come from the Okabe-Ito palette (colour-blind safe).
"""

from __future__ import annotations

import os

import numpy as np
import xarray as xr

OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442",
             "#000000")


def plot_snapshots(ds: xr.Dataset, times, path: str | os.PathLike | None = None,
                   color_by: str = "fluid"):
    """Particles at the saved frames nearest to ``times`` (s), with the box walls.

    color_by: ``fluid`` (one colour per fluid id) or ``speed`` (|v|, m s-1).
    Returns the matplotlib Figure (saved to ``path`` when given; PNG or PDF by suffix).
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds.attrs["domain"]))
    t = ds["time"].values
    idx = [int(np.argmin(np.abs(t - tt))) for tt in times]
    ncol = len(idx)
    width = 2.6 * ncol
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, axes = plt.subplots(1, ncol, figsize=(width, 2.6 * aspect + 0.9), squeeze=False,
                             sharey=True, constrained_layout=True)
    fluid = ds["fluid"].values
    names = str(ds.attrs.get("fluid_names", "")).split(",")
    size = max(0.3, 4000.0 / max(ds.sizes["particle"], 1))
    mappable = None
    for ax, i in zip(axes[0], idx):
        x = ds["x"].isel(time=i).values
        y = ds["y"].isel(time=i).values
        if color_by == "speed":
            speed = np.hypot(ds["u"].isel(time=i).values, ds["v"].isel(time=i).values)
            mappable = ax.scatter(x, y, s=size, c=speed, cmap="cividis", linewidths=0,
                                  vmin=0)
        else:
            for f in np.unique(fluid):
                sel = fluid == f
                label = names[f] if f < len(names) and names[f] else f"fluid {f}"
                ax.scatter(x[sel], y[sel], s=size, color=OKABE_ITO[f % len(OKABE_ITO)],
                           linewidths=0, label=label)
        ax.add_patch(matplotlib.patches.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin,
                                                  fill=False, lw=1.5, color="k"))
        ax.set_xlim(xmin - 0.02 * (xmax - xmin), xmax + 0.02 * (xmax - xmin))
        ax.set_ylim(ymin - 0.02 * (ymax - ymin), ymax + 0.02 * (ymax - ymin))
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[i]:.3f} s", fontsize=10)
        ax.set_xlabel("x (m)")
    axes[0][0].set_ylabel("y (m)")
    if mappable is not None:
        fig.colorbar(mappable, ax=axes[0].tolist(), label="speed |v| (m s$^{-1}$)",
                     shrink=0.8)
    elif len(np.unique(fluid)) > 1:
        axes[0][-1].legend(loc="upper right", markerscale=4, fontsize=8)
    if path is not None:
        fig.savefig(path, dpi=150)
        plt.close(fig)
    return fig

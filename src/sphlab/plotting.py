"""Figures from run records (xarray Datasets): particles, walls, units on every axis.

Colours come from the Okabe-Ito palette (colour-blind safe).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import xarray as xr

OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442",
             "#000000")


PARTICLES = "particles"  # the gid of the scatters that draw particles


def fluid_color(f: int) -> str:
    """The colour of fluid id ``f`` (the palette repeats after eight fluids)."""
    return OKABE_ITO[int(f) % len(OKABE_ITO)]


def scatter_frame(ax, ds: xr.Dataset, i: int, *, color_by: str = "fluid", size: float = 1.0,
                  vmax: float | None = None, names: list[str] | None = None):
    """Scatter the particles of frame ``i``: by fluid (one colour and, with ``names``, one
    legend label per fluid id) or by speed |v| (m s-1, cividis from 0 to ``vmax``).
    Returns the speed scatter (for a colour bar) or None. The one frame-drawing code of
    the snapshots, snapshot grids and movies. The scatters carry the gid ``PARTICLES``, so
    that :func:`save` rasterizes them in vector output."""
    x = ds["x"].isel(time=i).values
    y = ds["y"].isel(time=i).values
    if color_by == "speed":
        speed = np.hypot(ds["u"].isel(time=i).values, ds["v"].isel(time=i).values)
        return ax.scatter(x, y, s=size, c=speed, cmap="cividis", vmin=0, vmax=vmax,
                          linewidths=0, gid=PARTICLES)
    fluid = ds["fluid"].values
    for f in np.unique(fluid):
        sel = fluid == f
        kw = {}
        if names is not None:
            kw["label"] = names[f] if f < len(names) and names[f] else f"fluid {f}"
        ax.scatter(x[sel], y[sel], s=size, color=fluid_color(f), linewidths=0,
                   gid=PARTICLES, **kw)
    return None


def draw_boundary(ax, attrs, lw=1.5) -> None:
    """Draw the run's boundary: the box walls (an open side dashed and grey), or the
    circle of a circular domain; and its obstacles."""
    import matplotlib.patches as mpatches

    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(attrs["domain"]))
    if attrs.get("boundary") == "circle":
        r = float(attrs.get("circle_r_max", (xmax - xmin) / 2))
        ax.add_patch(mpatches.Circle((0.0, 0.0), r, fill=False, lw=lw, color="k"))
        ax.add_patch(mpatches.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False,
                                        lw=0.5, ls=":", color="0.5"))  # the hashing box
    else:
        sides = str(attrs.get("open_sides", "none")).split(",")
        if "left" in sides or "right" in sides:  # an open side: dashed and grey
            for side, (a, b) in {"bottom": ((xmin, ymin), (xmax, ymin)),
                                 "right": ((xmax, ymin), (xmax, ymax)),
                                 "top": ((xmax, ymax), (xmin, ymax)),
                                 "left": ((xmin, ymax), (xmin, ymin))}.items():
                style = ({"ls": "--", "color": "0.55", "lw": 0.8 * lw} if side in sides
                         else {"color": "k", "lw": lw})
                ax.add_patch(mpatches.Polygon([a, b], closed=False, fill=False, **style))
        else:
            ax.add_patch(mpatches.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin,
                                            fill=False, lw=lw, color="k"))
    import json

    for ob in json.loads(attrs.get("obstacles", "[]") or "[]"):
        style = {"facecolor": "0.6", "edgecolor": "k", "lw": lw}
        if ob["type"] == "disc":
            ax.add_patch(mpatches.Circle((ob["x"], ob["y"]), ob["r"], **style))
        elif ob["type"] == "rectangle":
            ax.add_patch(mpatches.Rectangle((ob["xmin"], ob["ymin"]), ob["xmax"] - ob["xmin"],
                                            ob["ymax"] - ob["ymin"], **style))
        else:
            ax.add_patch(mpatches.Polygon(np.asarray(ob["points"]), closed=True, **style))


def run_title(attrs, name: str | None = None) -> str:
    """'<name>: N = ..., kappa = ..., mu = ..., beta = ..., dt = ... s' (name: the scenario
    by default; the workflow gives sweep and point), and the run's status when it did not
    run to its end ('UNSTABLE at step k: reason')."""
    def num(key, fmt="g"):
        try:
            return format(float(attrs[key]), fmt)
        except (KeyError, TypeError, ValueError):
            return "?"

    text = (f"{name or attrs.get('scenario', 'run')}: "
            f"N = {attrs.get('n_initial', attrs.get('N', '?'))}"
            f", kappa = {num('kappa')}, mu = {num('mu')}, beta = {num('beta')}, "
            f"dt = {num('dt', '.3g')} s")
    status = str(attrs.get("status", "ok"))
    if status == "unstable":
        reason = str(attrs.get("unstable_reason", "")).split(":")[0]
        text += f" - UNSTABLE at step {attrs.get('unstable_step', '?')} ({reason})"
    elif status != "ok":
        text += f" - {status.upper()} (not a finished run)"
    return text


def plot_snapshots(ds: xr.Dataset, times, path: str | os.PathLike | None = None,
                   color_by: str = "fluid", title: str | None = None):
    """Particles at the saved frames nearest to ``times`` (s), with the box walls.

    color_by: ``fluid`` (one colour per fluid id) or ``speed`` (|v|, m s-1). title: what
    the figure's title names the run by (:func:`run_title`; default: its scenario).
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
    # room beside the panels of equal aspect for the y label and a speed colour bar
    # (constrained layout shrinks such panels but cannot move them off the labels)
    width = 2.6 * ncol + 0.5 + (1.1 if color_by == "speed" else 0.0)
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, axes = plt.subplots(1, ncol, figsize=(width, 2.6 * aspect + 0.9), squeeze=False,
                             sharey=True, constrained_layout=True)
    fluid = ds["fluid"].values
    names = [n.strip() for n in str(ds.attrs.get("fluid_names", "")).split(",")]
    # marker size from the particles shown (a run with sources has empty slots too)
    shown = max((int(np.isfinite(ds["x"].isel(time=i).values).sum()) for i in idx), default=1)
    size = max(0.3, 4000.0 / max(shown, 1))
    vmax = shared_speed_limit([ds], times) if color_by == "speed" else None
    for ax, i in zip(axes[0], idx):
        mappable = scatter_frame(ax, ds, i, color_by=color_by, size=size, names=names,
                                 vmax=vmax)
        draw_boundary(ax, ds.attrs)
        ax.set_xlim(xmin - 0.02 * (xmax - xmin), xmax + 0.02 * (xmax - xmin))
        ax.set_ylim(ymin - 0.02 * (ymax - ymin), ymax + 0.02 * (ymax - ymin))
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[i]:.3f} s", fontsize=10)
        ax.set_xlabel("x (m)")
    axes[0][0].set_ylabel("y (m)")
    if mappable is not None:
        fastest = max(float(np.nanmax(np.hypot(ds["u"].isel(time=i).values,
                                               ds["v"].isel(time=i).values), initial=0.0))
                      for i in idx)
        fig.colorbar(mappable, ax=axes[0].tolist(), label="speed |v| (m s$^{-1}$)",
                     shrink=0.8, extend="max" if fastest > vmax else "neither")
    elif len(fluid):  # coloured by fluid: which colour is which (one fluid too)
        axes[0][-1].legend(loc="upper right", markerscale=4, fontsize=8)
    suptitle(fig, run_title(ds.attrs, title), fontsize=9)
    if path is not None:
        save(fig, [path])
    return fig


# ----------------------------------------------------------------------------- study figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@functools.cache
def _software() -> str:
    """'sphlab <version> (git <commit>, sources sha256 <16 hex>)', once per process."""
    from sphlab import __version__, provenance

    return (f"sphlab {__version__} (git {provenance.git_commit() or 'none'}, sources "
            f"sha256 {provenance.source_digest()[:16]})")


def file_metadata(path) -> dict:
    """The metadata a figure file gets: the code that made it (PNG ``Software``, PDF
    ``Creator``; matplotlib's own entry stays in PNG ``Software``'s place otherwise)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return {"Software": _software()}
    if suffix == ".pdf":
        return {"Creator": _software()}
    return {}


def save(fig, paths) -> None:
    """Save a figure to each path (PNG, PDF by suffix) and close it. The layout engine
    runs for the first file only; the other files reuse its layout (the same figure).
    In a vector file (PDF, SVG, EPS) the particle scatters (gid ``PARTICLES``) are
    embedded as images at 300 dpi (PNG: 150 dpi): text, lines and walls stay vectors, and
    a file of tens of thousands of particles stays small and quick to write and to open.
    Each file names the code that made it (:func:`file_metadata`)."""
    for i, p in enumerate(paths):
        vector = Path(p).suffix.lower() in (".pdf", ".svg", ".eps", ".ps")
        particles = [c for ax in fig.axes for c in ax.collections if c.get_gid() == PARTICLES]
        for c in particles:
            c.set_rasterized(vector)
        fig.savefig(p, dpi=300 if vector else 150, metadata=file_metadata(p))
        if i == 0 and fig.get_layout_engine() is not None:
            fig.set_layout_engine("none")
    _plt().close(fig)


def _colors(n):
    return [OKABE_ITO[i % len(OKABE_ITO)] for i in range(n)]


def _sweep_curves(sweep: xr.Dataset, dim: str, fixed: dict, label: str, variables, ylabels,
                  log: bool, unit: str = ""):
    """One panel per variable, one curve per value of ``dim`` (others fixed, nearest)."""
    plt = _plt()
    sel = sweep.sel(fixed, method="nearest") if fixed else sweep
    fig, axes = plt.subplots(1, len(variables), figsize=(9.0, 3.6), constrained_layout=True)
    values = sel[dim].values
    for color, val in zip(_colors(len(values)), values):
        one = sel.sel({dim: val})
        status = str(one["status"].values)
        text = f"{label} = {val:g}{unit}" + (" (unstable)" if status != "ok" else "")
        style = "-" if status == "ok" else ":"
        for ax, name in zip(axes, variables):
            # each run's own frames (sweep.nc pads a run with NaN after its last frame)
            values, times = one[name].values, one["time"].values
            ok = np.isfinite(values) & np.isfinite(times)
            (ax.semilogy if log else ax.plot)(times[ok], values[ok], style, color=color,
                                               label=text)
    for ax, ylabel in zip(axes, ylabels):
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        if not log and spans_decades([y for line in ax.get_lines() for y in line.get_ydata()]):
            ax.set_yscale("log")  # a blow-up beside stable runs: decades on a log axis
            ylabel_text = ax.get_ylabel()
            ax.set_ylabel(f"{ylabel_text} (log scale)")
        ax.grid(alpha=0.3, which="both")
    axes[-1].legend(fontsize=7)
    if fixed:
        fig.suptitle(", ".join(f"{k} = {float(sel[k]):g}" for k in fixed), fontsize=9)
    return fig


def energy_curves(sweep: xr.Dataset, dim: str, fixed: dict, label: str, unit: str = ""):
    """Kinetic and total energy against time, one curve per value of ``dim``."""
    return _sweep_curves(sweep, dim, fixed, label, ("kinetic", "total"),
                         ("kinetic energy (J m$^{-1}$)", "total energy (J m$^{-1}$)"),
                         log=False, unit=unit)


def compressibility_curves(sweep: xr.Dataset, dim: str, fixed: dict, label: str,
                           unit: str = ""):
    """max and mean |rho/rho0 - 1| against time, one curve per value of ``dim``."""
    return _sweep_curves(sweep, dim, fixed, label, ("max_compression", "mean_compression"),
                         ("max |rho/rho0 - 1| (1)", "mean |rho/rho0 - 1| (1)"), log=True,
                         unit=unit)


def wall_losses(table):
    """Fraction of the initial mechanical energy lost by the end of the run, against beta."""
    plt = _plt()
    t = table.sort_values("beta")
    fig, ax = plt.subplots(figsize=(4.8, 3.6), constrained_layout=True)
    lost = 1 - t["energy_ratio_end"].to_numpy(dtype=float)
    ax.plot(t["beta"], lost, "o-", color=OKABE_ITO[0])
    # the axis follows the data: a negative 'loss' (the energy grew) stays in view
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    finite = lost[np.isfinite(lost)]
    if finite.size:
        lo, hi = min(0.0, float(finite.min())), max(0.0, float(finite.max()))
        pad = 0.1 * (hi - lo) or 0.05
        ax.set_ylim(lo - pad, hi + pad)
    if finite.size and finite.min() < 0:
        ax.text(0.02, 0.03, "below 0: the total energy grew", transform=ax.transAxes,
                fontsize=7, color="0.3")
    ax.set_xlabel("wall damping beta (1)")
    ax.set_ylabel("energy lost by t_end, 1 - E(t_end)/E(0) (1)")
    ax.set_title("E = kinetic + potential + internal", fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def stability_map(table, h: float, dt: float, rho0: float = 1000.0):
    """Status of every (kappa, mu) run, with the limits predicted from c dt / h = 1 and
    from the viscous rate 10 mu dt / (rho0 h^2) = 1."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.4, 4.4), constrained_layout=True)
    ok = table["status"] == "ok"
    ax.scatter(table.loc[ok, "kappa"], table.loc[ok, "mu"], s=70, marker="o",
               color=OKABE_ITO[2], label="ok")
    kinds = sorted(set(table.loc[~ok, "fail_kind"]))
    markers = ["X", "s", "^", "D", "v"]
    for i, kind in enumerate(kinds):
        sel = (~ok) & (table["fail_kind"] == kind)
        ax.scatter(table.loc[sel, "kappa"], table.loc[sel, "mu"], s=80,
                   marker=markers[i % len(markers)], color=OKABE_ITO[3 + i % 3],
                   label=f"unstable ({kind})")
    for _, row in table.loc[~ok].iterrows():
        ax.annotate(f"{row['fail_step'] * row['dt']:.2g} s", (row["kappa"], row["mu"]),
                    textcoords="offset points", xytext=(6, 4), fontsize=7)
    from sphlab.analysis import predicted_kappa_limit, predicted_mu_limit

    k_lim = predicted_kappa_limit(h, dt)
    mu_lim = predicted_mu_limit(h, dt, rho0)
    ax.axvline(k_lim, color="k", ls="--", lw=1, label=f"c dt / h = 1 (kappa = {k_lim:.3g})")
    ax.axhline(mu_lim, color="k", ls=":", lw=1,
               label=f"10 mu dt / (rho0 h$^2$) = 1 (mu = {mu_lim:.3g})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.margins(x=0.15, y=0.08)  # room for the failure-time labels of the outer points
    ax.set_xlabel("kappa (m$^2$ s$^{-2}$)")
    ax.set_ylabel("mu (Pa s)")
    ax.set_title(f"dam break, dt = {dt:.3g} s, h = {h:.3g} m", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.grid(alpha=0.3, which="both")
    return fig


def mixing_curves(analyses: list, labels: list[str]):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.8), constrained_layout=True)
    for color, an, lab in zip(_colors(len(analyses)), analyses, labels):
        ax.plot(an["time"], an["mixing"], color=color, label=lab)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("entropy mixing index (1)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def com_curves(analyses: list, labels: list[str]):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.8), constrained_layout=True)
    for color, an, lab in zip(_colors(len(analyses)), analyses, labels):
        for f, style in zip(an["fluid"].values, ("-", "--")):
            ax.plot(an["time"], an["com_y"].sel(fluid=f), style, color=color,
                    label=f"{lab}, fluid {f}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("centre-of-mass height (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    return fig


def snapshot_grid(runs: list, labels: list[str], times, color_by: str = "fluid"):
    """Rows of particle snapshots coloured by fluid or speed (one row per run)."""
    plt = _plt()
    nrow, ncol = len(runs), len(times)
    ds0 = runs[0]
    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds0.attrs["domain"]))
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.2 * ncol, 2.2 * aspect * nrow + 0.6),
                             squeeze=False, constrained_layout=True)
    vmax = shared_speed_limit(runs, times) if color_by == "speed" else None
    mappable = None
    for r, (ds, lab) in enumerate(zip(runs, labels)):
        xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds.attrs["domain"]))
        t = ds["time"].values
        size = max(0.3, 3000.0 / ds.sizes["particle"])
        for c, tt in enumerate(times):
            ax = axes[r][c]
            i = int(np.argmin(np.abs(t - tt)))
            ended = tt > t[-1] + 0.5 * (t[-1] - t[-2] if t.size > 1 else 0.0)
            if ended:
                # the run stopped before this time: say so instead of repeating its last frame
                ax.text(0.5, 0.5, f"run ended at t = {t[-1]:.3g} s\n({ds.attrs.get('status', '')})",
                        ha="center", va="center", transform=ax.transAxes, fontsize=7)
            else:
                mappable = scatter_frame(ax, ds, i, color_by=color_by, size=size,
                                         vmax=vmax) or mappable
            draw_boundary(ax, ds.attrs, lw=1.0)
            # a circle's hashing box (dotted) is the domain: a margin keeps it off the frame
            pad = 0.04 * (xmax - xmin) if ds.attrs.get("boundary") == "circle" else 0.0
            ax.set_xlim(xmin - pad, xmax + pad)
            ax.set_ylim(ymin - pad, ymax + pad)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(f"t = {tt if ended else t[i]:.2f} s", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{lab}\ny (m)", fontsize=7)
            if r == nrow - 1:
                ax.set_xlabel("x (m)", fontsize=7)
    if mappable is not None:  # one colour scale for every panel
        bar = fig.colorbar(mappable, ax=axes, shrink=0.8, pad=0.01)
        bar.set_label("speed |v| (m s$^{-1}$)", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    elif color_by == "fluid":
        _fluid_legend(fig, runs)
    return fig


def shared_speed_limit(runs: list, times) -> float:
    """The top of a speed colour scale shared by snapshot panels: the 99.5th percentile of
    |v| over every particle of every shown frame (a few splashing particles would
    otherwise wash out the rest), at least 1e-12 m s-1."""
    speeds = []
    for ds in runs:
        t = ds["time"].values
        for tt in times:
            i = int(np.argmin(np.abs(t - tt)))
            sp = np.hypot(ds["u"].isel(time=i).values, ds["v"].isel(time=i).values)
            speeds.append(sp[np.isfinite(sp)])
    allsp = np.concatenate(speeds) if speeds else np.zeros(1)
    return max(float(np.percentile(allsp, 99.5)) if allsp.size else 0.0, 1e-12)


def fluid_handles(runs) -> list:
    """Legend handles of the fluids of ``runs``, one per fluid id in ascending order, in
    the colours of :func:`fluid_color` (names from the first run's ``fluid_names``)."""
    import matplotlib.lines as mlines

    names = [n.strip() for n in str(runs[0].attrs.get("fluid_names", "")).split(",")] \
        if runs else []
    ids = sorted({int(f) for ds in runs for f in np.unique(ds["fluid"].values)})
    return [mlines.Line2D([], [], ls="", marker="o", color=fluid_color(f),
                          label=names[f] if f < len(names) and names[f] else f"fluid {f}")
            for f in ids]


def _fluid_legend(fig, runs) -> None:
    """One legend of the fluids (names from the first run that has them)."""
    handles = fluid_handles(runs)
    if len(handles) < 2:
        return
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7)


def text_width(text: str, fontsize: float) -> float:
    """The width (inches) of one line of ``text`` at ``fontsize`` (points), as drawn."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.font_manager import FontProperties

    w, _, _ = RendererAgg(10, 10, 72).get_text_width_height_descent(
        text, FontProperties(size=fontsize), ismath=False)
    return w / 72.0


def fit_text(parts, width: float, fontsize: float) -> str:
    """Join ``parts`` (each with its own trailing separator, e.g. ``"seed, "``) into lines
    no wider than ``width`` inches at ``fontsize``: the one line when it fits, else a
    break between parts, and within a part between words only where a part alone is too
    wide. The text is unchanged but for line breaks at spaces."""
    def pack(tokens):
        lines, cur = [], ""
        for tok in tokens:
            if cur and text_width((cur + tok).rstrip(), fontsize) > width:
                lines.append(cur.rstrip())
                cur = tok
            else:
                cur += tok
        return lines + [cur.rstrip()] if cur.strip() else lines
    out = []
    for line in pack(list(parts)):
        if text_width(line, fontsize) > width:
            words = line.split(" ")
            line = "\n".join(pack([w + " " for w in words[:-1]] + words[-1:]))
        out.append(line)
    return "\n".join(out)


def wrap_words(text: str, width: float, fontsize: float) -> str:
    """``text`` broken at spaces into lines no wider than ``width`` inches."""
    words = text.split(" ")
    return fit_text([w + " " for w in words[:-1]] + words[-1:], width, fontsize)


def suptitle(fig, text: str, fontsize: float = 8):
    """A figure title wrapped to the figure's width (a one-line title stays one line)."""
    return fig.suptitle(wrap_words(text, fig.get_figwidth() - 0.25, fontsize),
                        fontsize=fontsize)


def mark_coincident(ax, tolerance: float = 1e-3) -> int:
    """Give curves drawn on top of each other (the same x, and y within ``tolerance`` of
    the panel's y span) markers of their own colour and shape, staggered along the curve,
    and say so in their legend label, so that no curve hides another. Returns how many
    curves were marked."""
    lines = [ln for ln in ax.get_lines() if not str(ln.get_label()).startswith("_")]
    ys = [np.asarray(ln.get_ydata(), dtype=float) for ln in lines]
    finite = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.zeros(0)
    span = float(finite.max() - finite.min()) if finite.size else 0.0
    atol = tolerance * (span or 1.0)
    groups: list[list[int]] = []
    for i, ln in enumerate(lines):
        x = np.asarray(ln.get_xdata(), dtype=float)
        for g in groups:
            x0 = np.asarray(lines[g[0]].get_xdata(), dtype=float)
            if (x.shape == x0.shape and np.allclose(x, x0, rtol=1e-9, atol=0, equal_nan=True)
                    and np.allclose(ys[i], ys[g[0]], rtol=0, atol=atol, equal_nan=True)):
                g.append(i)
                break
        else:
            groups.append([i])
    marked = 0
    shapes = ("o", "s", "^", "D", "v", "P", "X", "*")
    for g in (g for g in groups if len(g) > 1):
        n = len(g)
        npts = ys[g[0]].size
        step = max(n, npts // 8)
        for k, i in enumerate(g):
            ln = lines[i]
            ln.set_marker(shapes[k % len(shapes)])
            ln.set_markersize(5)
            ln.set_markevery((k * step // n, step))
            others = n - 1
            ln.set_label(f"{ln.get_label()} (same as {others} other"
                         f"{'s' if others > 1 else ''})")
            marked += 1
    return marked


def spans_decades(values, decades: float = 2.0) -> bool:
    """Whether the positive finite values span more than ``decades`` powers of ten."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return v.size > 1 and float(np.log10(v.max() / v.min())) > decades


def _time_axes(axes, ylabels):
    """Label panels of curves against time: t on x, ylabels, a light grid, a legend each."""
    for ax, ylabel in zip(axes, ylabels):
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        mark_coincident(ax)  # e.g. jets of every angle fed at one rate
        ax.legend(fontsize=7)


def population_curves(runs: list, labels: list[str]):
    """Number of particles, and cumulative mass emitted / removed, against time."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    for color, ds, lab in zip(_colors(len(runs)), runs, labels):
        axes[0].plot(ds["time"], ds["n_active"], color=color, label=lab)
        axes[1].plot(ds["time"], ds["mass_in"], "-", color=color, label=f"{lab}: in")
        axes[1].plot(ds["time"], ds["mass_out"], "--", color=color, label=f"{lab}: out")
    _time_axes(axes, ("number of particles (1)", "cumulative mass (kg m$^{-1}$)"))
    return fig


def circle_curves(analyses: list, labels: list[str]):
    """Mechanical energy and the largest distance from the centre against time."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    for color, an, lab in zip(_colors(len(analyses)), analyses, labels):
        axes[0].plot(an["time"], an["total"], color=color, label=lab)
        axes[1].plot(an["time"], an["max_radius"], color=color, label=lab)
    r = float(analyses[0].attrs.get("circle_r_max", np.nan))
    axes[1].axhline(r, color="k", ls="--", lw=1, label="R_max")
    _time_axes(axes, ("total energy (J m$^{-1}$)", "max ||x|| over particles (m)"))
    return fig


def validation_curves(analyses: list, labels: list[str], exp, shift: float, which: str):
    """Simulated Z(T) (which='front') or H(tau) (which='height') against the experiment,
    raw (left) and with the gate shift (right)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8), sharey=True, constrained_layout=True)
    for ax, s, title in ((axes[0], 0.0, "raw"), (axes[1], shift, f"simulation delayed by {shift:g}")):
        for color, an, lab in zip(_colors(len(analyses)), analyses, labels):
            if which == "front":
                ax.plot(an["T"] + s, an["Z"], color=color, label=lab)
            else:  # T = t sqrt(2g/a) and tau = t sqrt(g/a): a shift in T is / sqrt(2) in tau
                ax.plot(an["tau"] + s / np.sqrt(2.0), an["H"], color=color, label=lab)
        if which == "front":
            ax.plot(exp["T"], exp["Z"], "ko", ms=4, mfc="none", label="Martin & Moyce Table 2")
            ax.plot(exp["T"], 1 + 2 * exp["T"], "k:", lw=1, label="shallow water Z = 1 + 2T")
            ax.set_xlabel("T = t sqrt(2g/a) (1)")
            ax.set_ylabel("Z = x_f / a (1)")
            ax.set_xlim(0, float(exp["T"].max()) + 0.3)
            ax.set_ylim(0.8, float(exp["Z"].max()) * 1.6)
        else:
            ax.plot(exp["tau"], exp["H"], "ko", ms=4, mfc="none", label="Martin & Moyce Table 6")
            ax.set_xlabel("tau = t sqrt(g/a) (1)")
            ax.set_ylabel("H = h / 2a (1)")
            ax.set_xlim(0, float(exp["tau"].max()) + 0.3)
            top = max([1.05, *[float(np.nanmax(an["H"].values)) * 1.05 for an in analyses
                               if np.isfinite(an["H"].values).any()]])
            ax.set_ylim(0, top)  # the simulated H may start above 1 (the column expands)
            ax.axhline(1.0, color="0.5", lw=0.6, ls=":")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    return fig


def validation_errors(points, labels_by_point: dict):
    """Z_sim - Z_exp and H_sim - H_exp at the experimental points, per run (gate-shifted
    dashed, raw solid)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    for ax, table, xlabel, ylabel in ((axes[0], "surge", "T (1)", "Z_sim - Z_exp (1)"),
                                      (axes[1], "height", "tau (1)", "H_sim - H_exp (1)")):
        sub = points[points["table"] == table]
        for color, (point, lab) in zip(_colors(len(labels_by_point)), labels_by_point.items()):
            for shift, style in (("raw", "o-"), ("shifted", "s--")):
                p = sub[(sub["point"] == point) & (sub["shift"] == shift)]
                ax.plot(p["time_scaled"], p["difference"], style, ms=3, color=color,
                        label=f"{lab} ({shift})")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6)
    return fig


# ----------------------------------------------------------------------------- figures of a sweep
# One function per figure of sphlab.study.KINDS: each takes a sphlab.study.SweepData (only
# the inputs its Figure.needs are loaded) and returns a Figure. Labels come from the
# sweep's grid (sphlab.study.point_label), so no function knows a sweep's name.


def _name_of(data, key: str) -> str:
    return next(n for n, g in data.spec["grid"].items() if g["key"] == key)


def _slice(data, option: str, dim: str) -> float:
    value = data.options.get(option)
    if value is None:
        vals = sorted(float(v) for v in data.sweep[dim].values)
        value = vals[len(vals) // 2]
    return value


def fig_stability_map(data):
    from sphlab.analysis import one_value

    t = data.summary
    return stability_map(t, h=one_value(t, "h"), dt=one_value(t, "dt"))


def _legend_of(data, name: str) -> tuple[str, str]:
    """(label, unit suffix) of a swept parameter in curve legends: its grid ``label``
    (else its name) and `` <unit>`` (none for a dimensionless "1")."""
    from sphlab.study import DIMENSIONLESS

    entry = data.spec["grid"][name]
    unit = str(entry.get("unit", "")).strip()
    return entry.get("label") or name, "" if unit in DIMENSIONLESS else f" {unit}"


def fig_energy_by_kappa(data):
    k, m = _name_of(data, "physics.kappa"), _name_of(data, "physics.mu")
    return energy_curves(data.sweep, k, {m: _slice(data, "kappa_slice_mu", m)},
                         *_legend_of(data, k))


def fig_energy_by_mu(data):
    k, m = _name_of(data, "physics.kappa"), _name_of(data, "physics.mu")
    return energy_curves(data.sweep, m, {k: _slice(data, "mu_slice_kappa", k)},
                         *_legend_of(data, m))


def fig_compressibility_by_kappa(data):
    k, m = _name_of(data, "physics.kappa"), _name_of(data, "physics.mu")
    return compressibility_curves(data.sweep, k, {m: _slice(data, "kappa_slice_mu", m)},
                                  *_legend_of(data, k))


def fig_energy_by_beta(data):
    b = _name_of(data, "walls.beta")
    return energy_curves(data.sweep, b, {}, *_legend_of(data, b))


def fig_wall_losses(data):
    return wall_losses(data.summary)


def _end_time(runs) -> float:
    return max(float(r["time"].values[-1]) for r in runs)


def _case(ds) -> tuple[str, str, float]:
    """(density formulation, layout, rest-density ratio heavy/light) of a run or analysis."""
    dens = ds.attrs.get("density")
    if dens is None:  # a run record: from its resolved config
        import yaml

        cfg = yaml.safe_load(ds.attrs.get("config", "")) or {}
        dens = (cfg.get("physics") or {}).get("density", "seed")
    rho0 = np.atleast_1d(ds.attrs.get("fluid_rho0", [1.0, 1.0])).astype(float)
    return str(dens), str(ds.attrs.get("dam_break_layout", "")), float(rho0[-1] / rho0[0])


def _ratio_label(layout: str, key: float) -> str:
    """'1 : 4, heavy on top' / '1 : 4, light on top' (top_bottom: fluid 1 on top), '1 : 4,
    heavy right' / 'heavy left' (side_by_side: fluid 1 on the right), '1 : 1'; ``key`` is
    rho0 of fluid 1 / rho0 of fluid 0."""
    ratio = key if key >= 1 else 1.0 / key
    text = f"1 : {ratio:g}"
    if key != 1:
        heavier_one = key > 1
        text += {"top_bottom": ", heavy on top" if heavier_one else ", light on top",
                 "side_by_side": ", heavy right" if heavier_one else ", heavy left"
                 }.get(layout, "")
    return text


def _panels(items, layouts=None):
    """{(layout, formulation): [(ratio, item), ...] sorted by ratio}, with the sorted
    formulations and layouts (rows: layouts, columns: formulations)."""
    groups: dict = {}
    for it in items:
        dens, layout, ratio = _case(it)
        if layouts is not None and layout not in layouts:
            continue
        groups.setdefault((layout, dens), []).append((ratio, it))
    forms = sorted({k[1] for k in groups}, key=lambda d: (d != "seed", d))
    lays = sorted({k[0] for k in groups})
    return {k: sorted(v, key=lambda e: e[0]) for k, v in groups.items()}, forms, lays


_LAYOUT_NAME = {"top_bottom": "one layer over the other",
                "side_by_side": "side by side (lock exchange)"}


def _ratio_colors(items):
    ratios = sorted({_case(it)[2] for it in items})
    return {r: c for r, c in zip(ratios, _colors(len(ratios)))}


def _grid_of_panels(items, draw, ylabel, layouts=None, sharey=True):
    """Rows: layouts; columns: density formulations; draw(ax, ratio, item, color)."""
    plt = _plt()
    groups, forms, lays = _panels(items, layouts)
    colors = _ratio_colors(items)
    fig, axes = plt.subplots(max(1, len(lays)), max(1, len(forms)), squeeze=False,
                             sharex=True, sharey=sharey, constrained_layout=True,
                             figsize=(4.2 * max(1, len(forms)), 2.9 * max(1, len(lays))))
    for r, lay in enumerate(lays):
        for c, form in enumerate(forms):
            ax = axes[r][c]
            ax.set_ylabel(ylabel)  # before draw, which may name its own quantity
            for ratio, it in groups.get((lay, form), []):
                draw(ax, ratio, it, colors[ratio])
            # wrapped to the panel (the figure is 4.2 in a column; about 1 in of labels)
            ax.set_title(fit_text([f"{form}: ", _LAYOUT_NAME.get(lay, lay)], 3.2, 8),
                         fontsize=8)
            ax.grid(alpha=0.3)
            ax.set_xlabel("t (s)")
            ax.legend(fontsize=6)
    return fig


UNSTABLE_END = "x: last frame of a run that became unstable"


def _mark_end(ax, an, y, color):
    """A cross at the last frame of a run that became unstable (in the legend once)."""
    if an.attrs.get("status", "ok") != "ok":
        said = UNSTABLE_END in ax.get_legend_handles_labels()[1]
        ax.plot(an["time"].values[-1], y, "x", color=color, ms=6,
                label="_nolegend_" if said else UNSTABLE_END)


def fig_mixing_index(data):
    def draw(ax, ratio, an, color):
        ax.plot(an["time"], an["mixing"], color=color, label=_ratio_label(_case(an)[1], ratio))
        _mark_end(ax, an, float(an["mixing"].values[-1]), color)
        ax.set_ylim(0, 1)
    return _grid_of_panels(data.analyses, draw, "entropy mixing index (1)")


def _com_separation(an):
    """Heavy minus light centre-of-mass height (m) of a two-fluid analysis."""
    if "com_separation" in an:
        return an["com_separation"].values
    rho0 = np.atleast_1d(an.attrs["fluid_rho0"])
    heavy = 0 if rho0[0] > rho0[1] else 1
    return (an["com_y"].sel(fluid=heavy) - an["com_y"].sel(fluid=1 - heavy)).values


def fig_mixing_com(data):
    def draw(ax, ratio, an, color):
        sep = _com_separation(an)
        ax.plot(an["time"], sep, "-", color=color, label=_ratio_label(_case(an)[1], ratio))
        _mark_end(ax, an, float(sep[-1]), color)
    fig = _grid_of_panels(data.analyses, draw,
                          "heavy minus light\ncentre-of-mass height (m)", sharey=False)
    suptitle(fig, "falling: the heavy fluid sinks relative to the light; both layers "
                 "settling together leave it unchanged", fontsize=8)
    return fig


def fig_mixing_fronts(data):
    def draw(ax, ratio, an, color):
        if "front_heavy" not in an:
            return
        ax.plot(an["time"], an["front_heavy"], "-", color=color,
                label=_ratio_label(_case(an)[1], ratio))
        ax.plot(an["time"], an["front_light"], "--", color=color)
        _mark_end(ax, an, float(an["front_heavy"].values[-1]), color)
        fill = float(an.attrs["fill_depth"])
        length = float(an.attrs["run_length_heavy"])
        for yy in (fill, length - fill):  # the fit window of the constant-speed phase
            ax.axhline(yy, color="0.5", lw=0.6, ls=":")
    fig = _grid_of_panels(data.analyses, draw, "front distance from the lock (m)",
                          layouts=("side_by_side",))
    suptitle(fig, "solid: heavy current along the floor; dashed: light current along the "
                 "top; dotted: fit window", fontsize=8)
    return fig


def fig_mixing_froude(data):
    from sphlab.analysis import BENJAMIN_FROUDE

    plt = _plt()
    t = data.summary
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.4), sharey=True, constrained_layout=True)
    lock = t[t["layout"] == "side_by_side"]
    arrangement = (lock["arrangement"].fillna("") if "arrangement" in lock
                   else lock["layout"].map(lambda _: ""))
    forms = sorted(lock["density"].unique(), key=lambda d: (d != "seed", d))
    markers = ("o", "s", "^", "D")
    nothing = True
    for ax, side in zip(axes, ("heavy", "light")):
        values = lock[f"froude_{side}"].to_numpy(dtype=float) if len(lock) else np.zeros(0)
        if np.isfinite(values).any():
            nothing = False
            for i, form in enumerate(forms):
                for j, arr in enumerate(sorted(set(arrangement))):
                    g = lock[(lock["density"] == form) & (arrangement == arr)]
                    g = g.sort_values("rho_ratio")
                    if not np.isfinite(g[f"froude_{side}"].to_numpy(dtype=float)).any():
                        continue
                    ax.plot(g["rho_ratio"], g[f"froude_{side}"], marker=markers[i % 4],
                            ls="-" if j == 0 else "--", color=OKABE_ITO[i],
                            mfc=None if j == 0 else "none",
                            label=f"{form}" + (f", {arr}" if arr else ""))
            ratios = lock["rho_ratio"].to_numpy(dtype=float)
            ratios = ratios[np.isfinite(ratios) & (ratios > 0)]
            if ratios.size and ratios.max() / ratios.min() >= 10:
                ax.set_xscale("log")  # a log axis only where the ratios span a decade
            if ratios.size:
                ax.set_xticks(sorted(set(ratios)), [f"{r:g}" for r in sorted(set(ratios))])
                ax.minorticks_off()
        else:
            ax.text(0.5, 0.8, "no front fitted over a\nconstant-speed phase:\nnothing to plot",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9,
                    bbox={"facecolor": "white", "edgecolor": "0.7"})
            ax.set_xticks([])
        ax.axhline(BENJAMIN_FROUDE, color="k", ls=":", lw=1,
                   label=f"Benjamin (1968): {BENJAMIN_FROUDE:g}")
        ax.set_xlabel("rest-density ratio rho_heavy / rho_light (1)")
        ax.set_title(f"{side} current", fontsize=9)
        ax.grid(alpha=0.3)
    if nothing:
        axes[0].set_ylim(0, 2 * BENJAMIN_FROUDE)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=max(1, len(labels)),
               fontsize=7)
    axes[0].set_ylabel("Froude number U / sqrt(g' H) (1)")
    return fig


def fig_mixing_zone(data):
    from sphlab.analysis import RESOLVED_SPACINGS

    def draw(ax, ratio, an, color):
        if "mixing_zone" not in an:
            return
        w = an["mixing_zone"].values
        ax.plot(an["time"], w - w[0], color=color, label=_ratio_label(_case(an)[1], ratio))
        _mark_end(ax, an, float(w[-1] - w[0]), color)
        s = float(an.attrs["spacing"])
        ax.axhline(RESOLVED_SPACINGS * s, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]),
                    top=max(ax.get_ylim()[1], 1.2 * RESOLVED_SPACINGS * s))
    fig = _grid_of_panels(data.analyses, draw, "W(t) - W(0) (m)",
                          layouts=("top_bottom",))
    suptitle(fig, f"growth of the mixing-zone width; dotted: {RESOLVED_SPACINGS:g} spacings, "
                 "above which the zone counts as resolved", fontsize=8)
    return fig


def fig_mixing_interface(data):
    """rho/rho0 - 1 of the particles near the interface in the first saved frames of the
    heavy-over-light case at ``options.interface_ratio``, one row per formulation."""
    plt = _plt()
    target = float(data.options.get("interface_ratio", 4.0))
    # heavy over light: fluid 1 (on top) the heavier
    runs = [ds for ds in data.runs if _case(ds)[1] == "top_bottom" and _case(ds)[2] >= 1]
    if not runs:
        runs = list(data.runs)
    best = min({_case(ds)[2] for ds in runs}, key=lambda r: abs(r - target))
    runs = sorted([ds for ds in runs if _case(ds)[2] == best],
                  key=lambda ds: (_case(ds)[0] != "seed", _case(ds)[0]))
    ncol = 3
    fig, axes = plt.subplots(len(runs), ncol, squeeze=False, constrained_layout=True,
                             figsize=(3.4 * ncol, 1.9 * len(runs) + 0.6))
    lim = 0.0
    frames = []
    for ds in runs:
        s = float(ds.attrs["spacing"])
        y0 = ds["y"].isel(time=0).values
        fluid = ds["fluid"].values
        y_if = 0.5 * (y0[fluid == 0].max() + y0[fluid == 1].min())  # the initial interface
        row = []
        for i in range(min(ncol, ds.sizes["time"])):
            x, y = ds["x"].isel(time=i).values, ds["y"].isel(time=i).values
            dev = ds["rho"].isel(time=i).values / ds["rho0"].values - 1.0
            near = np.abs(y - y_if) < 6 * s
            row.append((i, x[near], y[near], dev[near], y_if, s))
            if np.isfinite(dev[near]).any():
                lim = max(lim, float(np.nanmax(np.abs(dev[near]))))
        frames.append(row)
    lim = lim or 1.0
    sc = None
    for r, (ds, row) in enumerate(zip(runs, frames)):
        form = _case(ds)[0]
        for c, (i, x, y, dev, y_if, s) in enumerate(row):
            ax = axes[r][c]
            sc = ax.scatter(x, y, c=dev, s=4, cmap="PuOr_r", vmin=-lim, vmax=lim,
                            linewidths=0, gid=PARTICLES)
            ax.axhline(y_if, color="k", lw=0.5, ls=":")
            _, _, ymin, ymax = (float(v) for v in np.atleast_1d(ds.attrs["domain"]))
            ax.set_ylim(max(ymin, y_if - 6 * s), min(ymax, y_if + 6 * s))  # not past the walls
            ax.set_title(f"{form}, t = {float(ds['time'].values[i]):.3f} s", fontsize=8)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("x (m)", fontsize=7)
            if c == 0:
                ax.set_ylabel("y (m)", fontsize=7)
    if sc is not None:
        fig.colorbar(sc, ax=axes, shrink=0.8, label="rho / rho0 - 1 (1)")
    suptitle(fig, f"heavy over light, 1 : {best:g}: density field at the interface "
                 "(dotted: initial interface)", fontsize=9)
    return fig


def fig_mixing_snapshots(data):
    """The last frame of every run: rows (formulation, layout), columns ratio."""
    plt = _plt()
    groups, forms, lays = _panels(data.runs)
    rows = [(f, lay) for f in forms for lay in lays]
    ncol = max(len(v) for v in groups.values())
    ds0 = data.runs[0]
    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds0.attrs["domain"]))
    aspect = (ymax - ymin) / (xmax - xmin)
    width = max(3.2, 12.0 / ncol)  # inches a panel: at least 12 in across the figure
    # each title fits its panel: one line where it fits, else broken between its parts
    # (formulation, layout, ratio, time), as many lines as the narrowest panel needs
    titles = {}
    for form, lay in rows:
        for ratio, ds in groups.get((lay, form), []):
            i = ds.sizes["time"] - 1
            titles[id(ds)] = fit_text(
                [f"{form}, ", f"{_LAYOUT_NAME.get(lay, lay)}, ", f"{_ratio_label(lay, ratio)}: ",
                 f"t = {float(ds['time'].values[i]):.2f} s ({ds.attrs.get('status', '')})"],
                width - 0.3, 8)
    extra = max((t.count("\n") for t in titles.values()), default=0) * 8 * 1.2 / 72
    fig, axes = plt.subplots(len(rows), ncol, squeeze=False, constrained_layout=True,
                             figsize=(width * ncol,
                                      (width * aspect + 0.55 + extra) * len(rows) + 0.5))
    for r, (form, lay) in enumerate(rows):
        cases = groups.get((lay, form), [])
        for c in range(len(cases), ncol):
            axes[r][c].axis("off")
        for c, (ratio, ds) in enumerate(cases):
            ax = axes[r][c]
            i = ds.sizes["time"] - 1
            # markers about one lattice spacing across (points^2)
            dot = float(ds.attrs["spacing"]) / (xmax - xmin) * width * 72.0
            scatter_frame(ax, ds, i, size=max(0.5, 0.8 * dot * dot))
            draw_boundary(ax, ds.attrs, lw=0.8)
            ax.set_xlim(xmin, xmax)
            ax.set_ylim(ymin, ymax)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.set_title(titles[id(ds)], fontsize=8)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("y (m)", fontsize=7)
    _fluid_legend(fig, data.runs)  # which colour is the heavy fluid
    return fig


def fig_circle_snapshots(data):
    t_end = _end_time(data.runs)
    return snapshot_grid(data.runs, data.labels, [0.0, t_end / 6, t_end / 3, t_end],
                         color_by="speed")


def fig_circle_energy(data):
    return circle_curves(data.analyses, data.labels)


def fig_showcase_snapshots(data):
    t_end = _end_time(data.runs)
    return snapshot_grid(data.runs, data.labels, [0.0, t_end / 4, t_end / 2, t_end])


def fig_open_snapshots(data):
    t_end = _end_time(data.runs)
    return snapshot_grid(data.runs, data.labels, [0.0, t_end / 3, t_end], color_by="speed")


def fig_open_population(data):
    return population_curves(data.runs, data.labels)


def _validation_labels(data):
    return [f"N = {int(an.attrs['N'])}" for an in data.analyses]


def fig_validation_error_run(data, point):
    """The errors against experiment of one run (one point) of a validation sweep."""
    sub = data.validation[data.validation["point"] == point]
    return validation_errors(sub, {point: f"N = {int(sub['N'].iloc[0])}"})


def fig_validation_front(data):
    return validation_curves(data.analyses, _validation_labels(data), data.experiment["surge"],
                             data.settings["gate_shift_T"], "front")


def fig_validation_height(data):
    return validation_curves(data.analyses, _validation_labels(data),
                             data.experiment["height"], data.settings["gate_shift_T"], "height")


def fig_validation_error(data):
    return validation_errors(data.validation, dict(zip(data.points, _validation_labels(data))))


def fig_snapshots(data):
    """The snapshot run of a generic sweep: coloured by fluid where it has two or more
    (so they can be told apart), else by speed."""
    run = data.snapshot_run
    several = np.unique(run["fluid"].values).size > 1
    return plot_snapshots(run, data.spec["snapshots"]["times"],
                          color_by="fluid" if several else "speed",
                          title=" ".join(filter(None, (data.name, data.spec["snapshots"]
                                                       .get("point")))))  # as movies


def _grid_values(values) -> list:
    """The distinct values of a swept parameter in axis order: increasing when they are
    numbers (so an axis reads left to right, bottom to top), else in grid order."""
    vals = list(dict.fromkeys(values))
    if all(isinstance(v, int | float | np.integer | np.floating) for v in vals):
        return sorted(vals)
    return vals


def _tick(v) -> str:
    return f"{v:g}" if isinstance(v, float | np.floating) else str(v)


def fig_metric(data):
    """The chosen metric of every run: against the parameter (one swept parameter), or a
    heat map over the two (unstable runs crossed out).

    Axes are labelled by the grid entries' ``label`` and ``unit``, the metric by its
    name and unit (sphlab.analysis.SUMMARY_COLUMNS); numeric parameters increase to the
    right and upward. Against one parameter, the line "ok" joins the stable runs only (in
    order of the parameter when it is a number); the unstable runs are their own unjoined
    series, crosses at the value where they stopped, and triangles at the bottom of the
    axes for those whose metric is not finite; a y (or x) axis whose values span decades
    is logarithmic, so a blow-up does not flatten the stable runs. On the
    heat map the colours are scaled on the stable runs; an unstable run's cell is grey,
    crossed out corner to corner, its value printed on top."""
    from sphlab.analysis import column_label, grid_axis_label

    plt = _plt()
    metric = data.options["metric"]
    t = data.summary
    grid = data.spec["grid"]
    dims = list(grid)
    bad = (t["status"] != "ok").to_numpy()
    y_all = t[metric].to_numpy(dtype=float)
    stable = y_all[~bad & np.isfinite(y_all)]
    if len(dims) == 1:
        (d,) = dims
        fig, ax = plt.subplots(figsize=(5.6, 4.4), constrained_layout=True)
        values = t[d].to_numpy()
        numeric = np.issubdtype(values.dtype, np.number)
        x = values if numeric else np.arange(values.size)
        y = y_all
        order = np.argsort(x, kind="stable") if numeric else np.arange(x.size)
        ok = order[~bad[order]]
        if ok.size:
            ax.plot(x[ok], y[ok], "o-", color=OKABE_ITO[0], label="ok")
            right = x[ok].max() if numeric else x[ok][-1]
            for xi, yi in zip(x[ok], y[ok]):  # readable however far an unstable run lies
                if np.isfinite(yi):  # the rightmost label leftwards: inside the axes
                    last = xi == right and x[ok].size > 1
                    ax.annotate(f"{yi:.3g}", (xi, yi), textcoords="offset points",
                                xytext=(-4, 5) if last else (4, 5), fontsize=7,
                                ha="right" if last else "left", color=OKABE_ITO[0])
        stopped = bad & np.isfinite(y)
        if stopped.any():
            ax.plot(x[stopped], y[stopped], "X", ls="none", ms=10, color=OKABE_ITO[3],
                    label="unstable (value where it stopped)")
        no_value = bad & ~np.isfinite(y)
        if no_value.any():
            # no value to place it at: x in data, y a fixed fraction of the axes' height
            ax.plot(x[no_value], np.full(no_value.sum(), 0.04), "v", ls="none", ms=9,
                    color=OKABE_ITO[3], transform=ax.get_xaxis_transform(), clip_on=False,
                    label="unstable, no finite value (marked at the axis bottom)")
        if spans_decades(y[np.isfinite(y)], 1.0) and np.all(y[np.isfinite(y)] > 0):
            ax.set_yscale("log")  # an unstable run's blow-up beside the stable runs
        if not numeric:
            ax.set_xticks(x, [str(v) for v in values])
        elif np.all(x > 0) and spans_decades(x):
            ax.set_xscale("log")  # e.g. kappa 100 ... 1e5: decades on a log axis
        if not np.isfinite(y).any():  # e.g. a front speed where no run has a front
            ax.text(0.5, 0.5, f"no run has a value of\n{column_label(metric, unit=False)}",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9)
            ax.set_yticks([])
            if numeric:  # the axis spans the runs' values, not matplotlib's empty default
                lo, hi = float(np.min(x)), float(np.max(x))
                if ax.get_xscale() == "log":  # padded by a factor: no limit at or below 0
                    ax.set_xlim(lo / 1.5, hi * 1.5)
                else:
                    pad = 0.08 * (hi - lo) if hi > lo else 0.5 * (abs(lo) or 1.0)
                    ax.set_xlim(lo - pad, hi + pad)
                ax.set_xticks(np.unique(x))
        ax.set_xlabel(grid_axis_label(d, grid[d]))
        ax.set_ylabel(column_label(metric))
        ax.set_title(f"{data.name}: {column_label(metric, unit=False)}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.margins(y=0.12)  # room above the highest point for its value's label
        # below the axes: a marker at the axis edge stays in view
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18))
        return fig
    from matplotlib.colors import Normalize

    d0, d1 = dims
    v0 = _grid_values(t[d0].tolist())
    v1 = _grid_values(t[d1].tolist())
    values = np.full((len(v1), len(v0)), np.nan)
    for (_, row), is_bad in zip(t.iterrows(), bad):
        if not is_bad:
            values[v1.index(row[d1]), v0.index(row[d0])] = row[metric]
    fig, ax = plt.subplots(figsize=(1.3 * len(v0) + 3.4, 0.9 * len(v1) + 2.0),
                           constrained_layout=True)
    # unstable runs (and runs without a value): grey, no colour
    cmap = plt.get_cmap("cividis").with_extremes(bad="0.85")
    lo, hi = (float(stable.min()), float(stable.max())) if stable.size else (0.0, 1.0)
    if lo == hi:
        lo, hi = lo - 0.5 * (abs(lo) or 1.0), hi + 0.5 * (abs(hi) or 1.0)
    norm = Normalize(lo, hi)
    im = ax.imshow(np.ma.masked_invalid(values), origin="lower", cmap=cmap, norm=norm,
                   aspect="auto")
    fig.colorbar(im, ax=ax, label=column_label(metric) + "\n(stable runs)")
    for (_, row), is_bad in zip(t.iterrows(), bad):
        i, j = v1.index(row[d1]), v0.index(row[d0])
        value = row[metric]
        text = f"{value:.3g}" if np.isfinite(value) else "n/a"
        if is_bad:
            # crossed out corner to corner, under the printed value
            for dy in (-0.5, 0.5):
                ax.plot([j - 0.5, j + 0.5], [i - dy, i + dy], color=OKABE_ITO[3], lw=1.2,
                        zorder=2)
            ax.text(j, i, text + "\nunstable", ha="center", va="center", fontsize=7,
                    color="k", zorder=3,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "w", "ec": OKABE_ITO[3]})
        else:
            light = np.isfinite(value) and norm(value) > 0.6  # cividis: yellow at the top
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="k" if light else "w")
    ax.set_xlim(-0.5, len(v0) - 0.5)
    ax.set_ylim(-0.5, len(v1) - 0.5)
    ax.set_xticks(range(len(v0)), [_tick(v) for v in v0])
    ax.set_yticks(range(len(v1)), [_tick(v) for v in v1])
    ax.set_xlabel(grid_axis_label(d0, grid[d0]))
    ax.set_ylabel(grid_axis_label(d1, grid[d1]))
    ax.set_title(f"{data.name}: {column_label(metric, unit=False)}"
                 + ("\ncrossed out: unstable (grey, not on the colour scale)"
                    if bad.any() else ""), fontsize=9)
    return fig

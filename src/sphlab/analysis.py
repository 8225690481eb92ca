"""Analysis of run records: front, column height, energies, compressibility, mixing,
stability, sweep tables. Inputs are xarray Datasets of :func:`sphlab.open_run` (time in s).

Definitions (also in the report):

* **Front position** x_f(t) (dam-break runs only; the analysis of another scenario has
  no front or height, see :func:`has_dam_break_front`): the floor-level particles
  (within 4 cells of the floor) are binned in x into cells of width ``cell`` (default 2
  x the initial spacing); the *contiguous body* is the first run of cells, starting at
  the back wall, that each hold at least ``min_count`` particles (detached spray ahead
  of a gap does not count). The front is the right edge of that run's last cell
  (``edge="cell"``, the default: it moves in steps of one cell), or the foremost
  particle of the run plus half a spacing (``edge="particle"``).
  :data:`FRONT_DEFINITIONS` lists the definitions every analysis computes (the
  validation's sensitivity to the front definition).
* **Residual column height** h(t): the same construction along y, for particles within
  2 cells of the back wall; h is the top of the first contiguous run of cells from the
  floor. ``column_top`` is the highest of those particles plus half a spacing.
* **Energies** (per unit depth, J m-1): kinetic sum m |v|^2 / 2; potential -sum m g.(x -
  x_ref) with x_ref the box corner lowest in the potential; internal sum m kappa
  [ln(rho/rho0) + rho0/rho - 1]; total = kinetic + potential + internal.
* **Compressibility**: max and mean over particles of |rho/rho0 - 1|.
* **Mixing index** (entropy of fluid fractions on a coarse grid): particles are binned on
  a square grid of side ``cell`` (default 4 x spacing); in each occupied cell c with
  fluid fractions p_f, S_c = -sum_f p_f ln p_f / ln F (F = number of fluids); the index is
  the particle-weighted mean of S_c: 0 when every cell holds one fluid, 1 when every
  cell holds the fluids in equal parts. The grid is aligned with the interface of two
  layers, so that separated layers read 0: at the lock in x (``side_by_side``), and in y
  at the interface level y_i(t) (``top_bottom``, every frame, so a flat interface reads 0
  however far the layers settle); otherwise at the box corner.
* **Two layers** (``dam_break`` with layout ``side_by_side`` or ``top_bottom``, filling the
  tank's length; the heavy fluid is the one of larger rho0, fluid 1 on a tie). The fill
  depth H is the height of the initial lattice (top row + half a spacing).
* **Interface level** y_i(t) (``top_bottom``): the height with as many particles below it as
  the bottom fluid has (midway between the n-th and (n+1)-th lowest particle, n the bottom
  fluid's particles): where the interface of the same particles would lie if the fluids
  were separated by a flat interface. It follows the layers as they settle.
* **Centre-of-mass separation**: the heavy fluid's centre-of-mass height minus the light
  fluid's. Its change from t = 0 is negative when the heavy fluid sinks relative to the
  light (overturning, or a gravity current under the light fluid); a settling of both
  layers together does not change it.
* **Lock-exchange fronts** (``side_by_side``): the distance from the lock (the initial
  boundary between the fluids) of the heavy current's nose along the floor (heavy
  particles in the bottom quarter of H) and of the light current's nose along the top
  (light particles in the top quarter of the initial fill), each the edge of the first
  contiguous run of cells of width 2 spacings, starting behind the lock, that each hold at
  least 2 of the current's particles (spray ahead of a gap does not count). The front speed
  U is the least-squares slope of the distance over the frames where it lies between H
  and L - H (L: lock to end wall), the constant-speed phase between the release and the
  arrival at the wall (NaN with fewer than 4 frames there); Froude number
  Fr = U / sqrt(g' H), g' = g (rho_heavy - rho_light) / rho_heavy.
* **Mixing-zone width** W(t) (``top_bottom``): the integral width 6 sum_b f_b (1 - f_b) s of
  the horizontally averaged heavy fraction f_b in bands b one spacing s high, aligned so
  that a band edge lies at the interface level y_i(t). Separated layers give W = 0 exactly
  (every band holds one fluid), however they settle; a linear heavy-fraction profile across
  a zone of width w gives W = w. W(t) - W(0) is the growth. The growth coefficient alpha
  of h = alpha A g t^2 (h = W / 2, the penetration on either side; A = (rho_heavy -
  rho_light) / (rho_heavy + rho_light), the Atwood number) is the least-squares fit of
  W / 2 = c + alpha A g t^2 (with an offset c) over the frames where the zone is resolved,
  W - W(0) > ``RESOLVED_SPACINGS`` spacings, and has not reached H / 2; with fewer than 3
  such frames alpha is NaN ("not resolved").
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from sphlab.io import TIME_ATTRS, read_experiment
from sphlab.study import parse_point

G_STANDARD = 9.81

# The scalar columns of a sweep table (run_summary) a figure or the report names: what
# each holds and its unit ("1": dimensionless). One table, read by sphlab.plotting and
# sphlab.report.
SUMMARY_COLUMNS: dict[str, tuple[str, str]] = {
    "energy_ratio_end": ("energy left at the end, E(t_end)/E(0)", "1"),
    "energy_ratio_max": ("largest total energy, max E(t)/E(0)", "1"),
    "kinetic_end": ("kinetic energy at the last frame", "J m-1"),
    "kinetic_end_over_max": ("kinetic energy left, KE(t_end) / max KE", "1"),
    "front_speed": ("dam-break front speed", "m/s"),
    "max_compression": ("largest density deviation, max |rho/rho0 - 1|", "1"),
    "mixing_end": ("mixing index at the last frame", "1"),
    "t_end": ("time of the last saved frame", "s"),
    "max_radius": ("largest distance from the centre", "m"),
    "n_active_max": ("largest number of active particles", "1"),
    "mass_in_rate": ("mass flux in over the second half", "kg m-1 s-1"),
    "mass_out_rate": ("mass flux out over the second half", "kg m-1 s-1"),
}



def column_label(column: str, unit: bool = True) -> str:
    """'largest density deviation, max |rho/rho0 - 1| (1)' for an axis or a colour bar (the
    column's own name when it is not in :data:`SUMMARY_COLUMNS`)."""
    name, u = SUMMARY_COLUMNS.get(column, (column, ""))
    return f"{name} ({u})" if unit and u else name


def grid_axis_label(name: str, entry: Mapping[str, Any] | None) -> str:
    """An axis label of a swept parameter: its grid ``label`` (else its name) and its
    ``unit`` in parentheses ("(1)" for a dimensionless one, as every axis has a unit)."""
    entry = entry or {}
    label = entry.get("label") or name
    unit = str(entry.get("unit", "")).strip()
    return f"{label} ({unit})" if unit else label


def _domain(ds):
    return tuple(float(v) for v in np.atleast_1d(ds.attrs["domain"]))


def _moving(ds):
    return ds["fixed"].values == 0


def _first_run_edge(coord, lo, cell, min_count, n_cells):
    """Right edge of the first run of cells (from lo) each holding >= min_count points."""
    idx = np.floor((coord - lo) / cell).astype(np.int64)
    idx = idx[(idx >= 0) & (idx < n_cells)]
    counts = np.bincount(idx, minlength=n_cells)
    full = counts >= min_count
    if not full[0]:
        return np.nan
    gaps = np.flatnonzero(~full)
    last = (gaps[0] if gaps.size else n_cells) - 1
    return lo + (last + 1) * cell


def _extent(ds: xr.Dataset, along: str, across_limit: float, cell: float, min_count: int,
            name: str, long_name: str, edge: str = "cell") -> xr.DataArray:
    """Edge of the first contiguous run of occupied cells along x or y, from the lower wall,
    for the particles whose other coordinate is below ``across_limit``: the run's last
    cell edge (``edge="cell"``) or its foremost particle + half a spacing
    (``edge="particle"``)."""
    if edge not in ("cell", "particle"):
        raise ValueError(f"edge: got {edge!r}; expected 'cell' or 'particle'")
    xmin, xmax, ymin, ymax = _domain(ds)
    lo, hi = (xmin, xmax) if along == "x" else (ymin, ymax)
    n_cells = max(1, math.ceil((hi - lo) / cell))
    half = 0.5 * float(ds.attrs["spacing"])
    moving = _moving(ds)
    coord = ds[along].values
    other = ds["y" if along == "x" else "x"].values
    out = np.full(ds.sizes["time"], np.nan)
    for i in range(ds.sizes["time"]):
        sel = moving & (other[:, i] < across_limit) & np.isfinite(coord[:, i])
        c = coord[sel, i]
        run_edge = _first_run_edge(c, lo, cell, min_count, n_cells)
        if edge == "particle" and np.isfinite(run_edge):
            inside = c[c < run_edge]
            run_edge = float(inside.max()) + half if inside.size else np.nan
        out[i] = min(run_edge, hi)
    return xr.DataArray(out, coords={"time": ds["time"]}, dims="time", name=name,
                        attrs={"units": "m", "long_name": long_name})


# The front definitions every analysis computes: (variable, cell width in spacings, edge,
# what the report calls it). The first is the declared one (``front``, Z, the figures,
# the front speed and the validation verdict); the others measure how much the
# comparison with experiment depends on the definition.
FRONT_DEFINITIONS = (
    ("front", 2.0, "cell", "cell edge, cells of 2 spacings (declared)"),
    ("front_cells_1_5", 1.5, "cell", "cell edge, cells of 1.5 spacings"),
    ("front_cells_3", 3.0, "cell", "cell edge, cells of 3 spacings"),
    ("front_particles", 2.0, "particle", "foremost particle + half a spacing"),
)


def front_position(ds: xr.Dataset, cell: float | None = None, min_count: int = 2,
                   floor_band: float | None = None, edge: str = "cell") -> xr.DataArray:
    """Front position x_f(t) (m): see the module docstring. NaN when nothing is on the floor.
    The floor band is 4 cells of 2 spacings high whatever ``cell``, unless given."""
    s = float(ds.attrs["spacing"])
    cell = cell or 2.0 * s
    band = floor_band if floor_band is not None else 8.0 * s
    return _extent(ds, "x", _domain(ds)[2] + band, cell, min_count, "front",
                   "dam-break front position x_f", edge=edge)


def front_positions(ds: xr.Dataset) -> xr.Dataset:
    """Every front of :data:`FRONT_DEFINITIONS` (m), one variable each."""
    s = float(ds.attrs["spacing"])
    out = {}
    for name, cells, edge, text in FRONT_DEFINITIONS:
        da = front_position(ds, cell=cells * s, edge=edge)
        da.attrs["long_name"] = f"dam-break front position x_f ({text})"
        out[name] = da.rename(name)
    return xr.Dataset(out)


def column_height(ds: xr.Dataset, cell: float | None = None, min_count: int = 2,
                  edge: str = "cell") -> xr.DataArray:
    """Residual column height h(t) (m) at the back wall: see the module docstring."""
    cell = cell or 2.0 * float(ds.attrs["spacing"])
    return _extent(ds, "y", _domain(ds)[0] + 2 * cell, cell, min_count, "height",
                   "residual column height at x = xmin", edge=edge)


def column_top(ds: xr.Dataset) -> xr.DataArray:
    """Top of the column at the back wall (m): the highest particle of the contiguous column
    within 4 spacings of the wall, plus half a spacing (not in steps of a cell)."""
    out = column_height(ds, edge="particle").rename("column_top")
    out.attrs = {"units": "m", "long_name": "top of the column at x = xmin (particles)"}
    return out


def energies(ds: xr.Dataset) -> xr.Dataset:
    """Kinetic, potential, internal and total energy (J m-1) against time.

    internal: sum m e(rho), e = kappa [ln(rho/rho0) + rho0/rho - 1], the elastic energy of
    p = kappa (rho - rho0); total = kinetic + potential + internal (what the run's
    ``energy`` stability check watches).
    """
    xmin, xmax, ymin, ymax = _domain(ds)
    gx, gy = (float(v) for v in np.atleast_1d(ds.attrs["g"]))
    kappa = float(ds.attrs.get("kappa", 0.0))
    xref = xmin if gx <= 0 else xmax
    yref = ymin if gy <= 0 else ymax
    m = ds["mass"].where(ds["fixed"] == 0, 0.0)
    kinetic = (0.5 * m * (ds["u"] ** 2 + ds["v"] ** 2)).sum("particle")
    potential = (-m * (gx * (ds["x"] - xref) + gy * (ds["y"] - yref))).sum("particle")
    ratio = ds["rho"] / ds["rho0"]
    internal = (m * kappa * (np.log(ratio) + 1.0 / ratio - 1.0)).sum("particle")
    out = xr.Dataset({"kinetic": kinetic, "potential": potential, "internal": internal,
                      "total": kinetic + potential + internal})
    for name, text in (("kinetic", "kinetic energy"), ("potential", "potential energy"),
                       ("internal", "internal (elastic) energy"),
                       ("total", "total energy (kinetic + potential + internal)")):
        out[name].attrs = {"units": "J m-1", "long_name": text + " per unit depth"}
    return out


def compressibility(ds: xr.Dataset) -> xr.Dataset:
    """max and mean over the moving, active particles of the density deviation
    |rho/rho0 - 1| against time (a fixed obstacle's particles, whose density no pressure
    relaxes, and empty slots are left out, as in the energies)."""
    moving = xr.DataArray(_moving(ds), dims="particle")
    dev = abs(ds["rho"] / ds["rho0"] - 1.0).where(moving)
    if "active" in ds:
        dev = dev.where(ds["active"] != 0)
    out = xr.Dataset({"max_compression": dev.max("particle"),
                      "mean_compression": dev.mean("particle")})
    out["max_compression"].attrs = {"units": "1", "long_name": "largest density deviation "
                                    "max |rho/rho0 - 1| of the moving particles"}
    out["mean_compression"].attrs = {"units": "1", "long_name": "mean density deviation "
                                     "|rho/rho0 - 1| of the moving particles"}
    return out


def mixing_index(ds: xr.Dataset, cell: float | None = None) -> xr.DataArray:
    """Entropy mixing index in [0, 1] against time (see the module docstring): cells of
    side ``cell`` aligned with the interface of two layers, else with the box corner."""
    xmin, xmax, ymin, ymax = _domain(ds)
    cell = cell or 4.0 * float(ds.attrs["spacing"])
    fluid = ds["fluid"].values.astype(np.int64)
    n_f = int(fluid.max()) + 1 if fluid.size else 1
    moving = _moving(ds)
    x = ds["x"].values
    y = ds["y"].values
    nt = ds.sizes["time"]
    x0, y0 = np.full(nt, xmin), np.full(nt, ymin)
    layout = ds.attrs.get("dam_break_layout") if _two_layers(ds) is not None else None
    if layout == "side_by_side":
        x0[:] = _lock_x(ds)
    elif layout == "top_bottom":
        y0 = interface_level(ds).values
    out = np.full(nt, np.nan)
    if n_f < 2:
        out[:] = 0.0
    else:
        for i in range(nt):
            ok = moving & np.isfinite(x[:, i]) & np.isfinite(y[:, i])
            ci = np.floor((x[ok, i] - x0[i]) / cell).astype(np.int64)
            cj = np.floor((y[ok, i] - y0[i]) / cell).astype(np.int64)
            if not ci.size:
                continue
            _, cells = np.unique(np.stack([ci, cj]), axis=1, return_inverse=True)
            cells = cells.ravel()
            out[i] = entropy_index(cells, fluid[ok], int(cells.max()) + 1, n_f)
    return xr.DataArray(out, coords={"time": ds["time"]}, dims="time", name="mixing",
                        attrs={"units": "1", "long_name": "entropy mixing index"})


def entropy_index(cells: np.ndarray, fluid: np.ndarray, n_cells: int, n_fluids: int) -> float:
    """Particle-weighted mean over occupied cells of -sum_f p_f ln p_f / ln F."""
    counts = np.zeros((n_cells, n_fluids))
    np.add.at(counts, (cells, fluid), 1.0)
    total = counts.sum(axis=1)
    occ = total > 0
    p = counts[occ] / total[occ, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -np.where(p > 0, p * np.log(p), 0.0).sum(axis=1) / math.log(n_fluids)
    return float(np.sum(s * total[occ]) / np.sum(total[occ]))


def _fluid_axis(ds: xr.Dataset, ids) -> xr.DataArray:
    """The ``fluid`` coordinate of per-fluid series: the ids, named after the record's
    fluids (``fluid_names``, in id order)."""
    names = [n.strip() for n in str(ds.attrs.get("fluid_names", "")).split(",")]
    named = "; ".join(f"{int(i)} = {names[int(i)]}" for i in ids if int(i) < len(names))
    return xr.DataArray(ids, dims="fluid", name="fluid", attrs={
        "long_name": "fluid id" + (f" ({named})" if named else ""), "units": "1"})


def centre_of_mass_height(ds: xr.Dataset) -> xr.DataArray:
    """Height of the centre of mass of each fluid (m) on (fluid, time)."""
    fluid = ds["fluid"]
    ids = np.unique(fluid.values)
    rows = []
    for f in ids:
        sel = (fluid == f) & (ds["fixed"] == 0)
        m = ds["mass"].where(sel & np.isfinite(ds["y"]), 0.0)  # empty slots carry no mass
        rows.append((m * ds["y"]).sum("particle") / m.sum("particle"))
    out = xr.concat(rows, dim=_fluid_axis(ds, ids))
    out.name = "com_y"
    out.attrs = {"units": "m", "long_name": "centre-of-mass height of each fluid"}
    return out


def centre_of_mass_x(ds: xr.Dataset) -> xr.DataArray:
    """Horizontal position of the centre of mass of each fluid (m) on (fluid, time)."""
    fluid = ds["fluid"]
    ids = np.unique(fluid.values)
    rows = []
    for f in ids:
        sel = (fluid == f) & (ds["fixed"] == 0)
        m = ds["mass"].where(sel & np.isfinite(ds["x"]), 0.0)
        rows.append((m * ds["x"]).sum("particle") / m.sum("particle"))
    out = xr.concat(rows, dim=_fluid_axis(ds, ids))
    out.name = "com_x"
    out.attrs = {"units": "m", "long_name": "centre-of-mass x of each fluid"}
    return out


def _two_layers(ds: xr.Dataset):
    """(heavy fluid id, light fluid id, fill depth H (m)) of a two-fluid run, or None."""
    rho0 = np.atleast_1d(ds.attrs.get("fluid_rho0", []))
    if rho0.size != 2 or ds.attrs.get("dam_break_layout") not in ("side_by_side",
                                                                    "top_bottom"):
        return None
    heavy = 0 if rho0[0] > rho0[1] else 1
    ymin = _domain(ds)[2]
    y0 = ds["y"].values[_moving(ds), 0]
    fill = float(np.nanmax(y0) - ymin + 0.5 * float(ds.attrs["spacing"]))
    return heavy, 1 - heavy, fill


def _lock_x(ds: xr.Dataset) -> float:
    """The lock of a side-by-side run: midway between the two fluids' nearest initial
    columns."""
    fluid = ds["fluid"].values
    moving = _moving(ds)
    x0 = ds["x"].values[moving, 0]
    f = fluid[moving]
    right = 1 if x0[f == 1].mean() > x0[f == 0].mean() else 0
    return float(0.5 * (x0[f == 1 - right].max() + x0[f == right].min()))


def interface_level(ds: xr.Dataset) -> xr.DataArray:
    """Interface level y_i(t) (m) of two layers one above the other: the height with as
    many particles below it as the bottom fluid (the one lower at t = 0) has."""
    fluid = ds["fluid"].values
    moving = _moving(ds)
    y = ds["y"].values
    y0 = y[moving, 0]
    f0 = fluid[moving]
    bottom = 0 if np.nanmean(y0[f0 == 0]) < np.nanmean(y0[f0 == 1]) else 1
    out = np.full(ds.sizes["time"], np.nan)
    for i in range(ds.sizes["time"]):
        ok = moving & np.isfinite(y[:, i])
        ys = np.sort(y[ok, i])
        n = int((ok & (fluid == bottom)).sum())
        if 0 < n < ys.size:
            out[i] = 0.5 * (ys[n - 1] + ys[n])
    return xr.DataArray(out, coords={"time": ds["time"]}, dims="time",
                        name="interface_level",
                        attrs={"units": "m", "long_name": "interface level y_i: as many "
                               "particles below it as the bottom fluid has"})


def _run_from(coord, lo, cell, n_cells, min_count=2):
    """Edge (from lo) of the first contiguous run of cells with >= min_count points, or lo
    when the first cell has fewer."""
    edge = _first_run_edge(coord, lo, cell, min_count, n_cells)
    return lo if np.isnan(edge) else edge


def lock_exchange_fronts(ds: xr.Dataset) -> xr.Dataset:
    """Distances from the lock of the heavy front along the floor and of the light front
    along the top (m) against time (see the module docstring)."""
    heavy, light, fill = _two_layers(ds)
    xmin, xmax, ymin, _ = _domain(ds)
    cell = 2.0 * float(ds.attrs["spacing"])
    fluid = ds["fluid"].values
    moving = _moving(ds)
    x, y = ds["x"].values, ds["y"].values
    x0 = x[moving, 0]
    right = 1 if x0[fluid[moving] == 1].mean() > x0[fluid[moving] == 0].mean() else 0
    lock = _lock_x(ds)
    heavy_sign = -1.0 if heavy == right else 1.0  # heavy on the right runs left (-x)
    reach = {-1.0: lock - xmin, 1.0: xmax - lock}
    out = {}
    for name, f, sign, band in (("front_heavy", heavy, heavy_sign, (ymin, ymin + 0.25 * fill)),
                                ("front_light", light, -heavy_sign,
                                 (ymin + 0.75 * fill, math.inf))):
        n_cells = max(1, math.ceil((reach[sign] + 2 * cell) / cell))
        vals = np.full(ds.sizes["time"], np.nan)
        for i in range(ds.sizes["time"]):
            sel = (moving & (fluid == f) & (y[:, i] >= band[0]) & (y[:, i] < band[1])
                   & np.isfinite(x[:, i]))
            c = sign * (x[sel, i] - lock)  # distance travelled beyond the lock
            vals[i] = max(_run_from(c, -2 * cell, cell, n_cells), 0.0)
        out[name] = xr.DataArray(vals, coords={"time": ds["time"]}, dims="time", attrs={
            "units": "m", "long_name": f"{name.split('_')[1]} current: front distance from "
                                       "the lock"})
    result = xr.Dataset(out)
    result.attrs = {"lock_x": float(lock), "fill_depth": fill,
                    "run_length_heavy": float(reach[heavy_sign]),
                    "run_length_light": float(reach[-heavy_sign])}
    return result


def mixing_zone_width(ds: xr.Dataset, levels: xr.DataArray | None = None) -> xr.DataArray:
    """Rayleigh-Taylor mixing-zone width W(t) (m): the integral width 6 sum_b f_b (1 - f_b) s
    over bands one spacing s high with an edge at the interface level (see the module
    docstring). ``levels``: y_i(t), computed when not given."""
    heavy, _, _ = _two_layers(ds)
    s = float(ds.attrs["spacing"])
    levels = interface_level(ds) if levels is None else levels
    fluid = ds["fluid"].values
    moving = _moving(ds)
    y = ds["y"].values
    out = np.full(ds.sizes["time"], np.nan)
    for i, level in enumerate(np.asarray(levels, float)):
        ok = moving & np.isfinite(y[:, i])
        if not ok.any() or not np.isfinite(level):
            continue
        b = np.floor((y[ok, i] - level) / s).astype(np.int64)
        b -= b.min()
        total = np.bincount(b)
        nh = np.bincount(b, weights=(fluid[ok] == heavy).astype(float))
        occ = total > 0
        f = nh[occ] / total[occ]
        out[i] = 6.0 * s * float(np.sum(f * (1.0 - f)))
    return xr.DataArray(out, coords={"time": ds["time"]}, dims="time", name="mixing_zone",
                        attrs={"units": "m", "long_name": "Rayleigh-Taylor mixing-zone "
                               "width W (integral width of the heavy fraction)"})


def centre_of_mass_separation(com_y: xr.DataArray, heavy: int) -> xr.DataArray:
    """Heavy minus light centre-of-mass height (m) against time."""
    out = com_y.sel(fluid=heavy) - com_y.sel(fluid=1 - heavy)
    out = out.drop_vars("fluid", errors="ignore").rename("com_separation")
    out.attrs = {"units": "m", "long_name": "centre-of-mass height of the heavy fluid "
                 "minus that of the light fluid"}
    return out


# Benjamin (1968): the Froude number U / sqrt(g' H) of an energy-conserving gravity current
# filling half the depth (the lock-exchange reference)
BENJAMIN_FROUDE = 0.5

# the Rayleigh-Taylor zone counts as resolved where it has grown by more than this many
# initial spacings (a zone thinner than two particle rows is the lattice's, not the flow's)
RESOLVED_SPACINGS = 2.0


def arrangement(layout: str, rho0) -> str:
    """Where the heavy fluid starts: 'heavy on top' / 'light on top' (top_bottom, fluid 1
    on top), 'heavy right' / 'heavy left' (side_by_side, fluid 1 on the right), 'equal
    densities'."""
    rho0 = np.atleast_1d(rho0).astype(float)
    if rho0.size != 2 or rho0[0] == rho0[1]:
        return "equal densities" if rho0.size == 2 else ""
    one_heavier = rho0[1] > rho0[0]
    if layout == "top_bottom":
        return "heavy on top" if one_heavier else "light on top"
    if layout == "side_by_side":
        return "heavy right" if one_heavier else "heavy left"
    return ""


def two_layer_summary(an: xr.Dataset) -> dict:
    """Scalars of a two-layer run: reduced gravity, Froude numbers of the lock-exchange
    fronts or the Rayleigh-Taylor growth, the centre-of-mass separation (NaN where they
    do not apply).

    ``mixing_zone_start`` is W(0), ``mixing_zone_max`` the largest growth W(t) - W(0);
    ``n_fit_rt`` the frames of the alpha fit (see the module docstring); ``com_sep_start``
    and ``com_sep_change`` the heavy-minus-light centre-of-mass separation at t = 0 and its
    change by the last frame (negative: the heavy fluid sank relative to the light);
    ``com_dy_heavy``, ``com_dy_light`` each fluid's own change of height."""
    out = {k: float("nan") for k in ("fill_depth", "g_reduced", "atwood", "U_heavy",
                                     "U_light", "froude_heavy", "froude_light", "n_fit_heavy",
                                     "n_fit_light", "mixing_zone_start", "mixing_zone_max",
                                     "rt_alpha", "n_fit_rt", "t_zone_half", "rho_ratio",
                                     "rho1_over_rho0", "com_sep_start", "com_sep_change",
                                     "com_dy_heavy", "com_dy_light")}
    out["layout"] = ""
    out["arrangement"] = ""
    rho0 = np.atleast_1d(an.attrs.get("fluid_rho0", []))
    if "fill_depth" not in an.attrs or rho0.size != 2:
        return out
    g = float(np.hypot(*np.atleast_1d(an.attrs["g"])))
    rh, rl = float(rho0.max()), float(rho0.min())
    fill = float(an.attrs["fill_depth"])
    gp = g * (rh - rl) / rh
    layout = str(an.attrs.get("dam_break_layout", ""))
    out.update(fill_depth=fill, g_reduced=gp, atwood=(rh - rl) / (rh + rl),
               rho_ratio=rh / rl, rho1_over_rho0=float(rho0[1] / rho0[0]), layout=layout,
               arrangement=arrangement(layout, rho0))
    t = an["time"].values
    if "com_y" in an:
        heavy = 0 if rho0[0] > rho0[1] else 1
        ch, cl = an["com_y"].sel(fluid=heavy).values, an["com_y"].sel(fluid=1 - heavy).values
        sep = ch - cl
        last = np.flatnonzero(np.isfinite(sep))
        if last.size:
            i = last[-1]
            out.update(com_sep_start=float(sep[0]), com_sep_change=float(sep[i] - sep[0]),
                       com_dy_heavy=float(ch[i] - ch[0]), com_dy_light=float(cl[i] - cl[0]))
    if "front_heavy" in an:
        for side in ("heavy", "light"):
            d = an[f"front_{side}"].values
            length = float(an.attrs[f"run_length_{side}"])
            sel = np.isfinite(d) & (d >= fill) & (d <= length - fill)
            out[f"n_fit_{side}"] = int(sel.sum())
            if sel.sum() >= 4:
                u = float(np.polyfit(t[sel], d[sel], 1)[0])
                out[f"U_{side}"] = u
                out[f"froude_{side}"] = u / math.sqrt(gp * fill) if gp > 0 else float("nan")
    if "mixing_zone" in an:
        w = an["mixing_zone"].values
        spacing = float(an.attrs["spacing"])
        fit = rt_growth(t, w, out["atwood"], g, spacing, fill)
        out.update(mixing_zone_start=float(w[0]),
                   mixing_zone_max=float(np.nanmax(w - w[0])), **fit)
        half = np.flatnonzero(w >= 0.5 * fill)
        out["t_zone_half"] = float(t[half[0]]) if half.size else float("nan")
    return out


def rt_growth(t, w, atwood: float, g: float, spacing: float, fill: float) -> dict:
    """alpha of h = alpha A g t^2 (h = W / 2) fitted with an offset over the frames where
    W - W(0) > RESOLVED_SPACINGS spacings and W <= H / 2: {"rt_alpha", "n_fit_rt"} (alpha
    NaN with fewer than 3 such frames, or without contrast)."""
    t = np.asarray(t, float)
    w = np.asarray(w, float)
    sel = (np.isfinite(w) & (w - w[0] > RESOLVED_SPACINGS * spacing) & (w <= 0.5 * fill)
           & (t > 0))
    alpha = float("nan")
    if sel.sum() >= 3 and atwood > 0:
        slope = np.polyfit(t[sel] ** 2, 0.5 * w[sel], 1)[0]
        alpha = float(slope / (atwood * g))
    return {"rt_alpha": alpha, "n_fit_rt": int(sel.sum())}


def predicted_kappa_limit(h: float, dt: float, courant: float = 1.0) -> float:
    """kappa above which the sound speed sqrt(kappa) violates c dt / h <= courant."""
    return (courant * h / dt) ** 2


def predicted_mu_limit(h: float, dt: float, rho0: float = 1000.0) -> float:
    """mu above which the viscous rate 10 mu / (rho0 h^2) of the pairwise term exceeds
    1 / dt (the explicit viscous limit of sphlab.integrate.default_dt without its factor)."""
    return rho0 * h * h / (10.0 * dt)


# the variables of a dam-break column (its front and residual height, and their scaled
# forms): computed only where the run is a dam break (see has_dam_break_front)
DAM_BREAK_VARIABLES = (*(name for name, *_ in FRONT_DEFINITIONS), "height", "column_top",
                       "Z", "T", "H", "tau")


def has_dam_break_front(attrs: Mapping[str, Any]) -> bool:
    """Whether a run (its record's or analysis's attributes) has a dam-break front: the
    ``dam_break`` scenario, or a record that does not name its scenario (hand-made),
    whose column leaves part of the floor free. Elsewhere (a circle, a balloon, a jet, a
    tunnel, or a column as wide as the box: the two-fluid lock exchange and layers) the
    floor-level construction of :func:`front_position` measures nothing: it gives the
    box's far wall."""
    scenario = attrs.get("scenario")
    if not (scenario is None or str(scenario) == "dam_break"):
        return False
    return not _fills_the_floor(attrs)


def _fills_the_floor(attrs: Mapping[str, Any]) -> bool:
    """A dam-break column at least as wide as the box (``dam_break_width``, ``domain``)."""
    width, domain = attrs.get("dam_break_width"), attrs.get("domain")
    if width is None or domain is None:
        return False
    xmin, xmax = (float(v) for v in np.atleast_1d(domain)[:2])
    return float(width) >= (xmax - xmin) * (1 - 1e-9)


def _history(previous: str | None, what: str) -> str:
    """CF ``history``: the input's lines, then one line for this step, dated and naming the
    code as the run records do (sphlab.provenance: its date, version and commit)."""
    from sphlab import provenance

    prov = provenance.run_provenance()
    line = (f"{prov['date_created']} {what} by sphlab {prov['sphlab_version']} (git "
            f"{prov['git_commit']})")
    return f"{previous}\n{line}" if previous else line


#: the record's provenance (sphlab.provenance) that its analysis keeps, as ``run_<name>``
#: (the analysis's own code is named in its history): the code and machine that made the
#: run, for the sweep tables
RUN_PROVENANCE = ("sphlab_version", "git_commit", "sphlab_source_sha256", "date_created",
                  "cpu_model", "cpu_target", "numba_threads")


def analyse_run(ds: xr.Dataset) -> xr.Dataset:
    """All time series of one run: energies, compressibility, mixing, centre-of-mass
    heights, and for a dam break its front and height (and their scaled forms);
    parameters and the run's provenance (``run_<name>``, :data:`RUN_PROVENANCE`) kept as
    attributes, the record's ``Conventions`` and its ``history`` with
    a line for this analysis.

    A run of another scenario has none of :data:`DAM_BREAK_VARIABLES` (they would hold
    the box's edges, not a front); its ``comment`` attribute says so."""
    a = float(ds.attrs.get("dam_break_width", np.nan))
    g = float(np.hypot(*np.atleast_1d(ds.attrs["g"]))) or G_STANDARD
    com_y = centre_of_mass_height(ds)
    dam_break = has_dam_break_front(ds.attrs)
    if not dam_break:
        a = np.nan
    parts = ([front_positions(ds), column_height(ds)] if dam_break else []) + [
        energies(ds), compressibility(ds), mixing_index(ds), com_y]
    if np.isfinite(a):
        parts.append(column_top(ds))
    layers = _two_layers(ds)
    extra_attrs = {}
    if layers is not None:
        parts += [centre_of_mass_x(ds), centre_of_mass_separation(com_y, layers[0])]
        if ds.attrs["dam_break_layout"] == "side_by_side":
            fronts = lock_exchange_fronts(ds)
            extra_attrs = dict(fronts.attrs)
            fronts.attrs = {}
            parts.append(fronts)
        else:
            levels = interface_level(ds)
            parts += [levels, mixing_zone_width(ds, levels)]
            extra_attrs = {"fill_depth": layers[2]}
    dev0 = (ds["rho"].isel(time=0) / ds["rho0"] - 1.0).values[_moving(ds)]
    dev0 = dev0[np.isfinite(dev0)]
    if dev0.size:  # the state the run starts from, before any step
        extra_attrs["initial_density_deviation_median"] = float(np.median(dev0))
        extra_attrs["initial_density_deviation_mean"] = float(np.mean(dev0))
    out = xr.merge(parts, compat="override")
    t = out["time"]
    if np.isfinite(a):
        height0 = float(ds.attrs.get("dam_break_height", 2 * a))
        xmin, _, ymin, _ = _domain(ds)
        out["Z"] = (out["front"] - xmin) / a
        out["Z"].attrs = {"units": "1", "long_name": "front position Z = x_f / a"}
        out["T"] = t * math.sqrt(2 * g / a)
        out["T"].attrs = {"units": "1", "long_name": "T = t sqrt(2 g / a)"}
        out["H"] = (out["height"] - ymin) / height0
        out["H"].attrs = {"units": "1", "long_name": "H = h / h0 (h0: initial height)"}
        out["tau"] = t * math.sqrt(g / a)
        out["tau"].attrs = {"units": "1", "long_name": "tau = t sqrt(g / a)"}
    for name in ("n_active", "mass_in", "mass_out"):
        if name in ds:
            out[name] = ds[name].reset_coords(drop=True) if name in ds.coords else ds[name]
    if ds.attrs.get("boundary") == "circle":
        out["max_radius"] = np.sqrt(ds["x"] ** 2 + ds["y"] ** 2).max("particle")
        out["max_radius"].attrs = {"units": "m", "long_name": "max distance from (0, 0)"}
    keep = ("scenario", "boundary", "circle_r_max", "circle_fill_level", "circle_tilt",
            "kappa", "mu", "beta", "h", "dt", "spacing", "N", "n_capacity", "n_initial",
            "t_end", "status",
            "unstable_step", "unstable_reason", "fluid_names", "fluid_rho0", "domain", "g",
            "dam_break_width", "dam_break_height", "dam_break_layout", "save_every",
            "mass_rule", "energy_check", "obstacles")
    out.attrs = {k: ds.attrs[k] for k in keep if k in ds.attrs}
    out.attrs.update({f"run_{k}": ds.attrs[k] for k in RUN_PROVENANCE if k in ds.attrs})
    out.attrs.update(extra_attrs)
    out.attrs["density"] = _formulation(ds)
    out.attrs["title"] = "sphlab run analysis"
    if "Conventions" in ds.attrs:  # the record's conventions, which the analysis keeps
        out.attrs["Conventions"] = ds.attrs["Conventions"]
    out.attrs["history"] = _history(ds.attrs.get("history"),
                                    "analysed (sphlab.analysis.analyse_run)")
    if not dam_break:
        why = ("its column fills the box's width (no free floor for a front)"
               if _fills_the_floor(ds.attrs) else
               f"scenario {ds.attrs.get('scenario')} has no dam-break column")
        out.attrs["comment"] = (
            f"No dam-break front, residual height or their scaled forms (Z, T, H, tau): "
            f"{why}.")
    out["time"].attrs = dict(TIME_ATTRS)  # CF's time coordinate, in s as the record's
    out["time"].encoding = {}
    return out


def _formulation(ds: xr.Dataset) -> str:
    """physics.density of a run record (from its resolved config; 'seed' before it existed)."""
    import yaml

    cfg = yaml.safe_load(ds.attrs.get("config", "")) or {}
    return str((cfg.get("physics") or {}).get("density", "seed"))


def one_value(table, column: str) -> float:
    """The value every run of ``table`` has in ``column`` (the stability map and its text
    are drawn at one dt and h); ValueError naming the values when the runs differ (the
    study's check refuses a stability sweep without a fixed dt)."""
    values = sorted(set(float(v) for v in table[column]))
    if len(values) != 1:
        raise ValueError(f"the stability sweep's runs have {column} in {values}; the map "
                         f"and its limits are for runs of one {column}")
    return values[0]


def front_speed(an: xr.Dataset) -> float:
    """Front speed (m s-1): least-squares slope of x_f(t) while the front runs from 1.25 a
    to 90% of the box (NaN if fewer than 3 frames qualify; exactly 0 when the front stays
    on one cell edge in all of them: the slope's round-off, 1e-15 m/s, is not a speed)."""
    if "front" not in an:  # no dam-break front (another scenario)
        return float("nan")
    a = float(an.attrs.get("dam_break_width", np.nan))
    xmin, xmax = (float(v) for v in np.atleast_1d(an.attrs["domain"])[:2])
    xf = an["front"].values
    t = an["time"].values
    reach = np.flatnonzero(xf >= xmin + 0.9 * (xmax - xmin))
    stop = reach[0] if reach.size else xf.size
    sel = np.zeros(xf.size, bool)
    sel[:stop] = True
    sel &= np.isfinite(xf) & (xf >= xmin + 1.25 * a)
    if sel.sum() < 3:
        return float("nan")
    if np.ptp(xf[sel]) == 0.0:
        return 0.0
    return float(np.polyfit(t[sel], xf[sel], 1)[0])


def _finite_max(values) -> float:
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else float("nan")


def _energy_peak(an: xr.Dataset) -> dict:
    """The largest total energy of the run relative to its initial value, and when."""
    e = an["total"].values
    t = an["time"].values
    finite = np.isfinite(e)
    if not finite.any() or e[0] == 0:
        return {"energy_ratio_max": np.nan, "t_energy_max": np.nan}
    i = int(np.nanargmax(np.where(finite, e, -np.inf)))
    return {"energy_ratio_max": float(e[i] / e[0]), "t_energy_max": float(t[i])}


def _kinetic_summary(an: xr.Dataset) -> dict:
    """The kinetic energy at the last frame with a finite value (J m-1), its largest value
    and when, and the two's ratio: how much of the motion is left (a tank at rest has
    settled when it is small; a run that gains energy ends near 1)."""
    ke = an["kinetic"].values
    t = an["time"].values
    finite = np.isfinite(ke)
    if not finite.any():
        return {"kinetic_end": np.nan, "kinetic_max": np.nan, "t_kinetic_max": np.nan,
                "kinetic_end_over_max": np.nan}
    i = int(np.nanargmax(np.where(finite, ke, -np.inf)))
    end = float(ke[finite][-1])
    return {"kinetic_end": end, "kinetic_max": float(ke[i]), "t_kinetic_max": float(t[i]),
            "kinetic_end_over_max": end / float(ke[i]) if ke[i] > 0 else np.nan}


def _column_rise(an: xr.Dataset) -> dict:
    """How far the column's top rose above its initial height (m), and when; NaN without
    a column."""
    if "column_top" not in an:
        return {"column_top_rise": np.nan, "t_column_top_rise": np.nan}
    top = an["column_top"].values
    if not np.isfinite(top[0]) or not np.isfinite(top).any():
        return {"column_top_rise": np.nan, "t_column_top_rise": np.nan}
    i = int(np.nanargmax(top))
    return {"column_top_rise": float(top[i] - top[0]),
            "t_column_top_rise": float(an["time"].values[i])}


def run_summary(an: xr.Dataset) -> dict:
    """One row of the sweep table."""
    e = an["total"].values
    finite = np.isfinite(e)
    e_end = e[finite][-1] if finite.any() else np.nan
    mixing = an["mixing"].values
    return {
        "kappa": an.attrs.get("kappa"), "mu": an.attrs.get("mu"), "beta": an.attrs.get("beta"),
        "N": an.attrs.get("N"), "h": an.attrs.get("h"), "dt": an.attrs.get("dt"),
        "status": an.attrs.get("status"),
        "fail_step": an.attrs.get("unstable_step") if an.attrs.get("status") != "ok" else -1,
        "fail_kind": str(an.attrs.get("unstable_reason", "")).split(":")[0],
        "t_end": float(an["time"].values[-1]),
        "t_end_config": float(an.attrs.get("t_end", np.nan)),
        "n_capacity": an.attrs.get("n_capacity", an.attrs.get("N")),
        "n_initial": an.attrs.get("n_initial", an.attrs.get("N")),
        "has_front": "front" in an.variables,  # a dam-break column that leaves floor free
        "front_speed": front_speed(an),
        "max_compression": float(np.nanmax(an["max_compression"].values)),
        "energy_ratio_end": float(e_end / e[0]) if e[0] != 0 else np.nan,
        **_energy_peak(an),
        **_kinetic_summary(an),
        "mixing_start": float(mixing[0]),
        "mixing_end": float(mixing[-1]),
        "n_fluids": int(an.sizes.get("fluid", 1)),  # ids in the slots (fixed too)
        "rho_dev0_median": float(an.attrs.get("initial_density_deviation_median", np.nan)),
        "rho_dev0_mean": float(an.attrs.get("initial_density_deviation_mean", np.nan)),
        "H_max": _finite_max(an["H"].values) if "H" in an else np.nan,
        **_column_rise(an),
        "max_radius": float(np.nanmax(an["max_radius"].values)) if "max_radius" in an
        else float("nan"),
        "r_max": float(an.attrs.get("circle_r_max", np.nan)),
        **_flux_summary(an),
        "spacing": an.attrs.get("spacing"),
        "density": an.attrs.get("density", "seed"),
        # the record's own words: particles.mass, and whether the energy check ran
        "mass_rule": str(an.attrs.get("mass_rule", "")),
        "energy_check": str(an.attrs.get("energy_check", "")),
        "obstacle_shapes": obstacles_text(an.attrs.get("obstacles")),
        **two_layer_summary(an),
        # the code and machine that made the run (the record's provenance)
        **{name: str(an.attrs.get(f"run_{name}", "")) for name in RUN_PROVENANCE},
    }


def obstacles_text(attr) -> str:
    """The obstacles of a record's ``obstacles`` attribute (JSON, as sphlab writes it) in
    words: 'disc r = 0.08 m at (0.75, 0.15); rectangle x 0.4 to 0.5, y 0 to 0.2 m;
    polygon of 5 vertices' (no square brackets: the text goes into figure captions);
    '' for none (or a record from before the attribute); the attribute itself where it
    is not the list sphlab writes."""
    if attr is None or attr == "":
        return ""
    try:
        obs = json.loads(attr)
    except (TypeError, ValueError):
        return str(attr)
    if not isinstance(obs, list) or not all(isinstance(o, dict) for o in obs):
        return str(attr)
    words = []
    for o in obs:
        kind = o.get("type")
        try:
            if kind == "disc":
                words.append(f"disc r = {o['r']:g} m at ({o['x']:g}, {o['y']:g})")
            elif kind == "rectangle":
                words.append(f"rectangle x {o['xmin']:g} to {o['xmax']:g}, "
                             f"y {o['ymin']:g} to {o['ymax']:g} m")
            elif kind == "polygon":
                words.append(f"polygon of {len(o['points'])} vertices")
            else:
                words.append(str(kind))
        except (KeyError, TypeError, ValueError):
            words.append(json.dumps(o))
    return "; ".join(words)


def _flux_summary(an: xr.Dataset) -> dict:
    """Population and mass fluxes over the second half of the run (open scenarios)."""
    if "n_active" not in an:
        return {"n_active_min": np.nan, "n_active_max": np.nan, "mass_in_rate": np.nan,
                "mass_out_rate": np.nan}
    t = an["time"].values
    half = t.size // 2
    span = t[-1] - t[half] if t.size > 1 and t[-1] > t[half] else np.nan  # 2 frames: none
    n = an["n_active"].values
    return {"n_active_min": int(n.min()), "n_active_max": int(n.max()),
            "mass_in_rate": float((an["mass_in"].values[-1] - an["mass_in"].values[half]) / span),
            "mass_out_rate": float((an["mass_out"].values[-1] - an["mass_out"].values[half])
                                   / span)}


def compare_with_experiment(T_sim, Z_sim, T_exp, Z_exp, shift: float = 0.0) -> dict:
    """RMS and max of Z_sim - Z_exp at the experimental points (sim at T - shift).

    ``shift`` delays the simulation (the gate delay of the experiment, +0.175 in T). Points
    outside the simulated range are skipped; ``n`` says how many were used.
    """
    T_sim = np.asarray(T_sim, float) + shift
    Z_sim = np.asarray(Z_sim, float)
    ok = np.isfinite(Z_sim)
    T_sim, Z_sim = T_sim[ok], Z_sim[ok]
    T_exp = np.asarray(T_exp, float)
    Z_exp = np.asarray(Z_exp, float)
    inside = (T_exp >= T_sim.min()) & (T_exp <= T_sim.max()) if T_sim.size else T_exp < -1
    if not inside.any():
        return {"rms": np.nan, "max_abs": np.nan, "n": 0, "diff": np.full(T_exp.size, np.nan)}
    diff = np.full(T_exp.size, np.nan)
    diff[inside] = np.interp(T_exp[inside], T_sim, Z_sim) - Z_exp[inside]
    d = diff[inside]
    return {"rms": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d))),
            "n": int(inside.sum()), "diff": diff}


def sweep_dataset(analyses: list[xr.Dataset], keys: list[tuple], dims: list[str],
                  grid: Mapping[str, Mapping[str, Any]] | None = None) -> xr.Dataset:
    """Stack per-run analyses into one Dataset with the swept parameters as dimensions
    (e.g. kinetic energy on (kappa, mu, frame)).

    Each run keeps its own frames: the dimension ``frame`` counts a run's saved frames and
    every per-frame quantity of a run, the data and the coordinates of its analysis alike
    (``time`` (s), ``step``, ``g_x``, ``g_y``, ``n_active``, ``mass_in``, ``mass_out``),
    is on (swept dims..., frame) with that run's own values. A run is padded with NaN only
    after its last frame (the outer join is over frame numbers, where a run really has no
    frame), so a stable run's curve has no gaps from other runs' failure times, and runs
    with different time steps (a resolution series) share one Dataset; an integer series
    (``step``, ``n_active``) becomes float where padding puts NaN into it. Every variable
    keeps its units and long name; ``status`` and ``fail_step`` hold each run's outcome.

    ``grid`` is the sweep's grid (name -> entry with ``key`` and optionally ``unit``, as
    in the study config): each swept coordinate gets the long name ``"<key> (swept)"``
    and, when its grid entry gives a ``unit``, that unit. Run records carry parameters as
    bare numbers, so a swept coordinate whose grid entry has no ``unit`` has no units
    attribute (and without ``grid``, its long name is ``"<name> (swept)"``).

    Global attributes: ``Conventions`` of the runs (when they agree), a ``history`` line
    for the stacking, and the runs' ``comment`` (why a variable is absent).
    """
    pieces, per_frame = [], {}
    for an in analyses:
        piece = an.drop_vars([v for v in an.data_vars if "fluid" in an[v].dims])
        piece = piece.drop_dims([d for d in ("fluid",) if d in piece.dims])
        n_frames = piece.sizes["time"]
        piece = piece.assign_coords(frame=("time", np.arange(n_frames)))
        piece = piece.swap_dims({"time": "frame"})
        # every coordinate on the frames is data of this run: stacked as such, each run
        # keeps its own series instead of the first run's
        series = [c for c in piece.coords if c not in piece.indexes]
        per_frame.update(dict.fromkeys(series))
        pieces.append(piece.reset_coords(series))
    attrs = {}
    for piece in pieces:
        for name in piece.variables:
            attrs.setdefault(name, dict(piece[name].attrs))
    index = pd.MultiIndex.from_tuples(keys, names=dims)
    stacked = xr.concat(pieces, dim="run", data_vars="all", coords="minimal",
                        compat="override", join="outer", combine_attrs="drop_conflicts")
    for name, a in attrs.items():
        if name in stacked.variables:
            stacked[name].attrs = a
    stacked["status"] = ("run", np.array([p.attrs.get("status", "") for p in pieces], dtype=str))
    stacked["status"].attrs = {"long_name": "run status (ok or unstable)"}
    stacked["fail_step"] = ("run", np.array(
        [int(p.attrs.get("unstable_step", -1)) for p in pieces], dtype=np.int64))
    stacked["fail_step"].attrs = {"units": "1",
                                  "long_name": "step at which the run became unstable (-1: ok)"}
    stacked = stacked.assign_coords(
        xr.Coordinates.from_pandas_multiindex(index, "run")).unstack("run")
    stacked = stacked.set_coords([name for name in per_frame if name in stacked])
    stacked = stacked.transpose(*dims, "frame")
    stacked["time"].attrs = {"units": "s", "long_name": "simulated time"}
    stacked["frame"].attrs = {"units": "1", "long_name": "saved frame of the run"}
    for dim in dims:
        entry = (grid or {}).get(dim) or {}
        stacked[dim].attrs = {"long_name": f"{entry.get('key', dim)} (swept)"}
        if entry.get("unit"):
            stacked[dim].attrs["units"] = str(entry["unit"])
    stacked.attrs = {"title": "sphlab sweep", "swept_dims": ",".join(dims)}
    conventions = {str(p.attrs["Conventions"]) for p in pieces if "Conventions" in p.attrs}
    if len(conventions) == 1:  # the runs' own (CF-1.11 for sphlab's records)
        stacked.attrs["Conventions"] = conventions.pop()
    stacked.attrs["history"] = _history(
        None, f"stacked the analyses of {len(pieces)} runs on ({', '.join(dims)}, frame) "
        "(sphlab.analysis.sweep_dataset; each run's own history is in its analysis file)")
    notes = dict.fromkeys(str(p.attrs["comment"]) for p in pieces if "comment" in p.attrs)
    if notes:  # e.g. why there is no dam-break front
        stacked.attrs["comment"] = " ".join(notes)
    return stacked


def sweep_outputs(paths: list[str], points: list[str], dims: list[str], sweep: str,
                  grid: Mapping[str, Mapping[str, Any]] | None = None):
    """(tidy DataFrame with one row per run, Dataset on the swept dims) of one sweep;
    ``grid`` is the sweep's grid, for the attributes of the swept coordinates."""
    rows, analyses, keys = [], [], []
    for path, point in zip(paths, points):
        with xr.open_dataset(path, decode_times=False) as an:
            an = an.load()
        values = parse_point(point, typed=True)
        rows.append({"sweep": sweep, "point": point, **values, **run_summary(an)})
        analyses.append(an)
        keys.append(tuple(values[d] for d in dims))
    table = pd.DataFrame(rows)
    # grid parameters first; a swept parameter keeps the name of its grid entry
    table = table.loc[:, ~table.columns.duplicated()]
    return table, sweep_dataset(analyses, keys, dims, grid)


def validate_against_experiment(paths, points, surge_csv, height_csv, shift_T: float):
    """RMS errors of Z (Table 2) and H (Table 6) per run, raw and with the gate shift.

    The shift delays the simulation by ``shift_T`` in T = t sqrt(2g/a), i.e. by
    shift_T / sqrt(2) in tau = t sqrt(g/a). Returns (summary, points) DataFrames.
    """
    surge = read_experiment(surge_csv)
    height = read_experiment(height_csv)
    rows, pts = [], []
    for path, point in zip(paths, points):
        with xr.open_dataset(path, decode_times=False) as an:
            an = an.load()
        a = float(an.attrs["dam_break_width"])
        g = float(np.hypot(*np.atleast_1d(an.attrs["g"]))) or G_STANDARD
        h0 = float(an.attrs.get("dam_break_height", 2 * a))
        row = {"point": point, **parse_point(point, typed=True), "N": int(an.attrs["N"]),
               "status": an.attrs["status"], "a": a, "kappa": float(an.attrs["kappa"]),
               "mu": float(an.attrs["mu"]), "beta": float(an.attrs["beta"]),
               "t_end": float(an["time"].values[-1]),
               "spacing": float(an.attrs["spacing"]),
               # the state it starts from: the measured density deviation, and the one
               # hydrostatic equilibrium needs at the floor, g h0 / kappa
               "rho_dev0_median": float(an.attrs.get("initial_density_deviation_median",
                                                     np.nan)),
               "rho_dev0_mean": float(an.attrs.get("initial_density_deviation_mean", np.nan)),
               "hydrostatic_dev_floor": g * h0 / float(an.attrs["kappa"]),
               "H_max": _finite_max(an["H"].values), **_column_rise(an)}
        xmin = _domain(an)[0]
        for name, *_ in FRONT_DEFINITIONS[1:]:
            if name in an:  # the sensitivity of the raw comparison to the front definition
                z = compare_with_experiment(an["T"], (an[name] - xmin) / a, surge["T"],
                                            surge["Z"], 0.0)
                row[f"rms_Z_raw_{name}"] = z["rms"]
        for label, shift in (("raw", 0.0), ("shifted", shift_T)):
            z = compare_with_experiment(an["T"], an["Z"], surge["T"], surge["Z"], shift)
            hh = compare_with_experiment(an["tau"], an["H"], height["tau"], height["H"],
                                         shift / math.sqrt(2.0))
            row.update({f"rms_Z_{label}": z["rms"], f"max_Z_{label}": z["max_abs"],
                        f"mean_Z_{label}": float(np.nanmean(z["diff"])) if z["n"] else np.nan,
                        f"n_Z_{label}": z["n"], f"rms_H_{label}": hh["rms"],
                        f"max_H_{label}": hh["max_abs"], f"n_H_{label}": hh["n"]})
            for (T, Zexp, d) in zip(surge["T"], surge["Z"], z["diff"]):
                pts.append({"point": point, "N": row["N"], "table": "surge", "shift": label,
                            "time_scaled": T, "experiment": Zexp, "difference": d})
            for (tau, Hexp, d) in zip(height["tau"], height["H"], hh["diff"]):
                pts.append({"point": point, "N": row["N"], "table": "height", "shift": label,
                            "time_scaled": tau, "experiment": Hexp, "difference": d})
        # the same raw comparison under the declared front definition, under its own name
        row["rms_Z_raw_front"] = row["rms_Z_raw"]
        rows.append(row)
    return pd.DataFrame(rows), pd.DataFrame(pts)

"""The study's metrics on hand-made records, each against a simple independent computation,
and the report's sentences, figures and PDF on the cases a reviewer found artefacts in:
the Rayleigh-Taylor width and alpha, the mixing index at t = 0, the centre-of-mass
separation, the wall losses, the validation verdict and its sensitivity, the start of the
column, run parameters, typed-in values and the PDF's formulas."""

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from sphlab import analysis as A
from sphlab import plotting
from sphlab import report as R

ROOT = Path(__file__).resolve().parents[1]
G = 9.81


def _record(x, y, *, fluid, times=None, spacing=0.01, domain=(0.0, 2.0, 0.0, 0.5),
            rho0=(1000.0, 4000.0), layout="top_bottom", u=None, v=None, rho=None, **attrs):
    """A two-fluid dam-break record: x, y (N, T); fluid ids (N,)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n, nt = x.shape
    fluid = np.asarray(fluid)
    times = np.arange(nt) * 0.1 if times is None else np.asarray(times, float)
    zeros = np.zeros((n, nt))
    rho0_p = np.asarray(rho0, float)[fluid]
    ds = xr.Dataset(
        {"x": (("particle", "time"), x), "y": (("particle", "time"), y),
         "u": (("particle", "time"), zeros if u is None else np.asarray(u, float)),
         "v": (("particle", "time"), zeros if v is None else np.asarray(v, float)),
         "rho": (("particle", "time"),
                 np.repeat(rho0_p[:, None], nt, axis=1) if rho is None else rho),
         "mass": ("particle", np.ones(n)), "rho0": ("particle", rho0_p),
         "fluid": ("particle", fluid), "fixed": ("particle", np.zeros(n, np.int8))},
        coords={"time": times, "particle": np.arange(n)})
    ds.attrs.update({"domain": np.array(domain), "g": np.array([0.0, -G]),
                     "spacing": spacing, "dt": 1e-3, "status": "ok", "unstable_step": -1,
                     "N": n, "fluid_rho0": np.array(rho0, float),
                     "dam_break_layout": layout, "kappa": 1000.0, **attrs})
    return ds


def _lattice(n_cols, n_rows, s, x0=0.0, y0=0.0):
    gx, gy = np.meshgrid(x0 + s * (np.arange(n_cols) + 0.5), y0 + s * (np.arange(n_rows) + 0.5))
    return gx.ravel(), gy.ravel()


def _layers(s=0.04, n_cols=50, rows=3, settle=0.0, squeeze=1.0, frames=2):
    """Heavy (fluid 1) over light (fluid 0), ``rows`` rows each, as the dam break lays them
    out; in the later frames every particle has settled by ``settle`` (m) and the rows
    are squeezed by ``squeeze`` towards the floor (a compressed, sunk lattice)."""
    x, y = _lattice(n_cols, 2 * rows, s)
    fluid = (y > rows * s).astype(int)
    ys = [y] + [y * squeeze - settle] * (frames - 1)
    return _record(np.repeat(x[:, None], frames, 1), np.stack(ys, 1), fluid=fluid, spacing=s,
                   domain=(0.0, n_cols * s, 0.0, 4 * rows * s))


# ----------------------------------------------------------------- Rayleigh-Taylor width


def test_mixing_zone_width_is_zero_for_separated_layers_however_they_settle():
    """The unperturbed lattice (and the same lattice settled by 0.37 spacings and squeezed
    by 5 %) has W = 0: every band one spacing high with an edge at the interface level
    holds one fluid. (Bands of 2 spacings from the floor put the interface inside a band:
    W(0) was one band, 2 spacings.)"""
    s = 0.04
    ds = _layers(s, settle=0.37 * s, squeeze=0.95)
    w = A.mixing_zone_width(ds).values
    assert w[0] == 0.0 and w[1] == 0.0
    level = A.interface_level(ds).values
    assert level[0] == pytest.approx(3 * s)  # midway between the two fluids' rows
    # the level follows the settled layers: midway between their rows in frame 1
    y = ds["y"].values[:, 1]
    fluid = ds["fluid"].values
    assert level[1] == pytest.approx(0.5 * (y[fluid == 0].max() + y[fluid == 1].min()))


def test_mixing_zone_width_of_a_known_profile():
    """100 light and 100 heavy particles, separated at t = 0; at t = 0.1 in rows of 20 with
    heavy fractions 0, 0, 0, 0.2, 0.4, 0.6, 0.8, 1, 1, 1. W is 6 s sum over rows of
    f (1 - f), computed here row by row."""
    s, n = 0.02, 20
    fractions = [0, 0, 0, 0.2, 0.4, 0.6, 0.8, 1, 1, 1]
    x0, y0 = _lattice(n, 10, s)  # row by row from the floor
    fluid = np.repeat([0, 1], 100)  # t = 0: the light particles fill the 5 lower rows
    x1, y1 = np.empty(200), np.empty(200)
    light, heavy = iter(range(100)), iter(range(100, 200))
    for k, f in enumerate(fractions):
        for i in range(n):
            p = next(heavy) if i < round(f * n) else next(light)
            x1[p], y1[p] = (i + 0.5) * s, (k + 0.5) * s
    ds = _record(np.stack([x0, x1], 1), np.stack([y0, y1], 1), fluid=fluid, spacing=s,
                 domain=(0.0, n * s, 0.0, 0.5))
    expected = 6 * s * sum(f * (1 - f) for f in fractions)
    w = A.mixing_zone_width(ds).values
    assert w[0] == 0.0
    assert w[1] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(4.8 * s)  # about the ramp's width, 5 rows


def _rt_analysis(w, times, s=0.01, fill=0.25, rho0=(1000.0, 4000.0)):
    """An analysis Dataset of a heavy-over-light run with the width series ``w``."""
    an = xr.Dataset({"mixing_zone": ("time", np.asarray(w, float))},
                    coords={"time": np.asarray(times, float)})
    an.attrs = {"fill_depth": fill, "fluid_rho0": np.array(rho0), "g": np.array([0.0, -G]),
                "spacing": s, "dam_break_layout": "top_bottom"}
    return an


def test_alpha_is_not_resolved_for_a_constant_width():
    """W constant at one band (the lattice): no growth, so no alpha (a fit through the
    origin gave alpha = W / (2 A g t^2) there, set only by the run's duration)."""
    t = np.linspace(0, 0.3, 16)
    out = A.two_layer_summary(_rt_analysis(np.full(t.size, 0.02), t))
    assert math.isnan(out["rt_alpha"]) and out["n_fit_rt"] == 0
    assert out["mixing_zone_start"] == pytest.approx(0.02)
    assert out["mixing_zone_max"] == 0.0  # the growth W(t) - W(0)


def test_alpha_is_fitted_with_an_offset_over_the_resolved_frames():
    """W = W0 + 2 alpha A g t^2: alpha comes back exactly from the frames where W - W(0)
    exceeds 2 spacings and W <= H/2, whatever W0."""
    s, fill, alpha = 0.01, 0.5, 0.03
    atwood = (4000 - 1000) / (4000 + 1000)
    t = np.linspace(0, 0.5, 26)
    w0 = 0.015
    w = w0 + 2 * alpha * atwood * G * t ** 2
    out = A.two_layer_summary(_rt_analysis(w, t, s=s, fill=fill))
    used = (w - w0 > 2 * s) & (w <= fill / 2)
    assert out["n_fit_rt"] == int(used.sum()) >= 3
    assert out["rt_alpha"] == pytest.approx(alpha, rel=1e-9)
    # the same growth stopped below 2 spacings: not resolved
    short = t < 0.2
    out = A.two_layer_summary(_rt_analysis(w[short], t[short], s=s, fill=fill))
    assert (w[short] - w0).max() < 2 * s and math.isnan(out["rt_alpha"])


# ----------------------------------------------------------------- mixing index


def _entropy(p):
    return 0.0 if p in (0.0, 1.0) else -(p * math.log(p) + (1 - p) * math.log(1 - p)) / math.log(2)


def test_mixing_index_of_separated_layers_is_zero_and_one_swap_counts():
    """Heavy over light, 3 rows each, cells of 4 spacings: 0 at t = 0 and after settling
    (the cells follow the interface level; from the floor, the cell holding the interface
    read about 0.5). One heavy and one light particle swapped across the interface, in one
    column of cells: the index of those two cells, each with one stranger among its n."""
    s = 0.04
    ds = _layers(s, settle=0.3 * s, squeeze=0.97, frames=3)
    fluid = ds["fluid"].values.copy()
    x, y = ds["x"].values[:, 2], ds["y"].values[:, 2]
    # in frame 2 swap the labels of the light particle just below the interface and the
    # heavy particle just above it, at the same x (inside the first column of cells)
    below = np.flatnonzero((fluid == 0) & np.isclose(x, 0.5 * s))
    above = np.flatnonzero((fluid == 1) & np.isclose(x, 0.5 * s))
    a, b = below[np.argmax(y[below])], above[np.argmin(y[above])]
    # a frame of its own: particles exchange places, labels stay with the particles
    xx, yy = ds["x"].values.copy(), ds["y"].values.copy()
    xx[[a, b], 2], yy[[a, b], 2] = xx[[b, a], 2], yy[[b, a], 2]
    ds = ds.assign(x=(("particle", "time"), xx), y=(("particle", "time"), yy))
    m = A.mixing_index(ds).values
    assert m[0] == 0.0 and m[1] == 0.0
    # cells of 4 s aligned with the level: the first column of cells holds 4 columns of
    # particles; below the level the cell holds 3 light rows (12 particles), above it 3
    # heavy rows (12): one stranger in each
    n_cell, total = 12, fluid.size
    expected = 2 * n_cell * _entropy(1 / n_cell) / total
    assert m[2] == pytest.approx(expected, rel=1e-12)


def test_mixing_index_of_a_lock_exchange_at_rest_is_zero():
    """Side by side with the lock at x = 1.0 m, not on an edge of cells of 4 spacings from
    the wall (0.16 m): the cells start at the lock, so the separated fluids read 0."""
    s = 0.04
    x, y = _lattice(50, 6, s)
    fluid = (x > 1.0).astype(int)
    ds = _record(x[:, None], y[:, None], fluid=fluid, spacing=s, layout="side_by_side")
    assert float(A.mixing_index(ds)[0]) == 0.0


# ----------------------------------------------------------------- centres of mass


def test_centre_of_mass_separation_ignores_settling_and_sees_an_overturn():
    """Frame 1: both layers sink by 0.02 m (settling): each centre of mass falls, their
    separation does not change. Frame 2: the layers trade places (an overturn): the
    separation changes by minus twice its start."""
    s = 0.04
    x, y = _lattice(50, 6, s)
    fluid = (y > 3 * s).astype(int)
    overturned = np.where(fluid == 1, y - 3 * s, y + 3 * s)
    ys = np.stack([y, y - 0.02, overturned], 1)
    ds = _record(np.repeat(x[:, None], 3, 1), ys, fluid=fluid, spacing=s)
    an = A.analyse_run(ds)
    sep = an["com_separation"].values
    start = y[fluid == 1].mean() - y[fluid == 0].mean()
    assert sep[0] == pytest.approx(start) and sep[1] == pytest.approx(start)
    out = A.run_summary(an.isel(time=[0, 1]))
    assert out["com_dy_heavy"] == pytest.approx(-0.02)
    assert out["com_dy_light"] == pytest.approx(-0.02)
    assert out["com_sep_change"] == pytest.approx(0.0, abs=1e-12)
    assert A.run_summary(an)["com_sep_change"] == pytest.approx(-2 * start)
    assert A.run_summary(an)["arrangement"] == "heavy on top"


# ----------------------------------------------------------------- fronts, energy, start


def _column(a=0.1, s=0.01, nt=4, U=1.0, rise=0.0):
    """A layer spreading on the floor (front a + U t) and a column at the back wall whose
    top is 2a + rise in frame 1."""
    times = np.linspace(0, 0.15, nt)
    n_max = 0
    frames = []
    for i, t in enumerate(times):
        gx, gy = _lattice(int(round((a + U * t) / s)), 4, s)
        cx, cy = _lattice(int(round(a / s)), int(round(2 * a / s)), s)
        px = np.concatenate([gx, cx])
        py = np.concatenate([gy, cy + (rise if i == 1 else 0.0)])
        frames.append((px, py))
        n_max = max(n_max, px.size)
    x = np.full((n_max, nt), np.nan)
    y = np.full((n_max, nt), np.nan)
    for i, (px, py) in enumerate(frames):
        x[:px.size, i], y[:py.size, i] = px, py
        x[px.size:, i], y[px.size:, i] = px[0], py[0]
    return _record(x, y, fluid=np.zeros(n_max, int), rho0=(1000.0,), layout="single",
                   times=times, spacing=s, domain=(0.0, 1.0, 0.0, 0.4),
                   dam_break_width=a, dam_break_height=2 * a, mu=0.1, beta=0.75)


def test_front_definitions_and_the_columns_rise():
    """Every front definition on a layer of known extent: the cell edges within one cell
    of the true edge, the particle front on it (foremost particle + s/2); the column's top
    from its particles, its rise and when."""
    s, a, U = 0.01, 0.1, 1.0
    ds = _column(a, s, U=U, rise=0.004)
    an = A.analyse_run(ds)
    true = a + U * ds["time"].values
    for name, cells, edge, _ in A.FRONT_DEFINITIONS:
        f = an[name].values
        if edge == "particle":
            assert np.allclose(f, np.round(true / s) * s)
        else:
            assert np.all((f >= true - 1e-12) & (f <= true + cells * s + 1e-12)), name
    assert float(an["column_top"][0]) == pytest.approx(2 * a)
    row = A.run_summary(an)
    assert row["column_top_rise"] == pytest.approx(0.004)
    assert row["t_column_top_rise"] == pytest.approx(float(ds["time"][1]))


def test_validation_reports_every_front_definition(tmp_path):
    """rms_Z_raw_<front> for each front definition, each the RMS of the interpolated Z
    against Table 2, computed here with np.interp."""
    s, a = 0.01, 0.1
    ds = _column(a, s, nt=12, U=1.5)
    ds["time"] = ds["time"] * 3  # long enough to cover some experimental points
    an = A.analyse_run(ds)
    path = tmp_path / "an.nc"
    an.to_netcdf(path)
    table, _ = A.validate_against_experiment(
        [path], ["n~1"], ROOT / "data/martin_moyce_1952_surge_table2.csv",
        ROOT / "data/martin_moyce_1952_height_table6.csv", 0.175)
    from sphlab.io import read_experiment

    surge = read_experiment(ROOT / "data/martin_moyce_1952_surge_table2.csv")
    T = an["T"].values
    inside = (surge["T"] >= T.min()) & (surge["T"] <= T.max())
    assert inside.sum() >= 3
    for name, *_ in A.FRONT_DEFINITIONS:
        z = (an[name].values - 0.0) / a
        d = np.interp(surge["T"][inside], T, z) - surge["Z"][inside]
        assert table[f"rms_Z_raw_{name}"].iloc[0] == pytest.approx(np.sqrt(np.mean(d ** 2)))
    assert table["rms_Z_raw_front"].iloc[0] == table["rms_Z_raw"].iloc[0]


def test_energy_peak_and_the_initial_density_deviation():
    """One particle falling and then thrown up: E(t)/E(0) peaks at the frame given; the
    first frame's median and mean of rho/rho0 - 1 over the particles."""
    x = np.array([[0.5, 0.5, 0.5], [0.2, 0.2, 0.2], [0.8, 0.8, 0.8]])
    y = np.full((3, 3), 0.1)
    u = np.array([[0.0, 2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    rho = np.array([[1000.0] * 3, [1030.0] * 3, [990.0] * 3])
    ds = _record(x, y, u=u, rho=rho, fluid=np.zeros(3, int), rho0=(1000.0,),
                 layout="single", dam_break_width=0.1, dam_break_height=0.2)
    an = A.analyse_run(ds)
    e = an["total"].values
    row = A.run_summary(an)
    assert row["energy_ratio_max"] == pytest.approx(e.max() / e[0])
    assert row["t_energy_max"] == pytest.approx(0.1)
    assert e[1] > e[0] and e[1] > e[2]
    assert row["rho_dev0_median"] == pytest.approx(0.0)
    assert row["rho_dev0_mean"] == pytest.approx((0.03 - 0.01) / 3)
    assert row["mixing_start"] == 0.0


# ----------------------------------------------------------------- report sentences


def test_wall_losses_say_when_the_energy_grew_and_the_figure_shows_it():
    bt = pd.DataFrame({"beta": [0.25, 0.75], "status": ["ok", "ok"],
                       "energy_ratio_end": [1.031, 0.994], "energy_ratio_max": [1.147, 1.149],
                       "t_energy_max": [0.24, 0.24]})
    text = R._beta_text(bt)["beta_sentences"]
    assert "gained 0.031 of its total energy at beta = 0.25" in text
    assert "lost 0.006 of its total energy at beta = 0.75" in text
    assert "lack of energy conservation, not the damping at the walls" in text
    assert "1.15 x E(0)" in text and "swamps" in text
    assert "lost -" not in text
    fig = plotting.wall_losses(bt)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert lo < 1 - 1.031 < 0.0 < 1 - 0.994 < hi  # the negative 'loss' in view, and 0
    assert any(list(line.get_ydata()) == [0.0, 0.0] for line in ax.get_lines())


def test_walls_text_without_growth_says_nothing_of_it():
    bt = pd.DataFrame({"beta": [0.0, 1.0], "status": ["ok", "ok"],
                       "energy_ratio_end": [0.3, 0.77], "energy_ratio_max": [1.0, 1.0],
                       "t_energy_max": [0.0, 0.0]})
    text = R._beta_text(bt)["beta_sentences"]
    assert "lost 0.7 of its total energy at beta = 0" in text
    assert "grew" not in text and "conservation" not in text


def _validation_table(**over):
    row = {"N": 512, "status": "ok", "rms_Z_raw": 0.11, "rms_Z_shifted": 0.08,
           "rms_H_raw": 0.04, "rms_H_shifted": 0.06, "n_Z_raw": 15, "n_Z_shifted": 15,
           "n_H_raw": 12, "n_H_shifted": 13, "mean_Z_raw": 0.05, "a": 0.1, "spacing": 0.00625,
           "kappa": 1000.0, "mu": 0.1, "beta": 0.75, "rms_Z_raw_front": 0.11,
           "rms_Z_raw_front_cells_1_5": 0.068, "rms_Z_raw_front_cells_3": 0.126,
           "rms_Z_raw_front_particles": 0.083, "rho_dev0_median": 0.0101,
           "rho_dev0_mean": 1e-17, "hydrostatic_dev_floor": 9.81 * 0.2 / 1000.0,
           "H_max": 1.06, "column_top_rise": 0.0085, "t_column_top_rise": 0.05}
    row.update(over)
    return pd.DataFrame([row])


def test_validation_verdict_is_on_the_raw_measure_with_its_source_and_sensitivity():
    """A shifted RMS under the goal does not make the goal met (it used to: either passed);
    the counts are each comparison's own (12 raw, 13 shifted); the goals' source is said;
    the sensitivity to the front definition is measured; the start is stated."""
    out = R._validation_text(_validation_table())
    text = out["validation_sentences"]
    assert "are not met for the front and met for the height" in text
    assert "12 points of Table 6" in text and "(13 points)" in text
    assert "the project's own goals" in text
    assert "RMS Z <= 0.1 and RMS H <= 0.05" in text
    sens = out["front_sensitivity"]
    assert "from 0.068 (cells of 1.5 spacings) to 0.126 (cells of 3 spacings)" in sens
    assert "met under 2 of the 4 definitions" in sens and "depends on" in sens
    assert "0.125 in Z" in sens  # 2 spacings / a
    assert "| 512 | 0.068 | 0.11 | 0.126 | 0.083 |" in out["table_front_sensitivity"]
    start = out["initial_state"]
    assert "+0.0101" in start and f"{0.0101 / 0.001962:.3g} x" in start
    assert "0 to round-off" in start and "8.5 mm" in start and "H reaches 1.06" in start
    out = R._validation_text(_validation_table(rms_Z_raw=0.09, rms_Z_raw_front=0.09,
                                               rms_Z_raw_front_cells_3=0.095))
    assert "the verdict on the front is the same under every definition" in \
        out["front_sensitivity"]


def test_stability_text_says_when_the_sweep_cannot_show_what_mu_does():
    km = pd.DataFrame({"kappa": [100.0, 100.0], "mu": [0.1, 1000.0],
                       "status": ["ok", "unstable"], "fail_kind": ["", "energy"],
                       "fail_step": [-1, 30], "dt": [4e-4, 4e-4], "front_speed": [2.9, np.nan],
                       "max_compression": [0.5, 0.15], "energy_ratio_end": [1.07, 26.6]})
    out = R._behaviour_text(km, 0.1, 100.0)
    assert "does not show how mu changes a stable flow" in out["mu_effect"]
    assert "E/E(0) = 26.6" in out["mu_effect"]
    section = (ROOT / "report/sections/stability.md").read_text()
    assert "takes energy out of the flow" not in section and "$mu_effect" in section


def test_open_text_says_whether_the_cap_was_reached():
    rows = pd.DataFrame({"sweep": ["jet", "jet"], "point": ["a~1", "a~2"],
                         "status": ["ok", "ok"], "n_active_min": [192, 192],
                         "n_active_max": [252, 640], "n_capacity": [640, 640]})
    text = R._open_text(rows, fluxes=False)["open_sentences"]
    assert "192 to 252 particles of 640 slots (`particles.max_particles`: the cap was not " \
           "reached)" in text
    assert "192 to 640 particles of 640 slots (`particles.max_particles`: the cap was " \
           "reached)" in text
    assert "up to a cap" not in R.SCENARIO_NOTES["jet"]


def test_header_names_the_study_files_and_what_is_typed_in(tmp_path):
    study = tmp_path / "quick.yaml"
    study.write_text("# The quick study (CI): tiny runs. More words.\nsweeps: {}\n")
    text = R.study_text(["config/config.yaml", str(study)])
    assert f"`{study}` (The quick study (CI): tiny runs)" in text
    typed = R.typed_in_text(0.175)
    assert "0.1" in typed and "0.05" in typed and "Benjamin" in typed and "0.175" in typed
    template = (ROOT / "report/template.md").read_text()
    assert "nothing is typed in" not in template
    assert "$study_files" in template and "$typed_in" in template


def test_run_params_of_a_section_and_its_figure_captions():
    table = pd.DataFrame({"N": [640, 640], "n_initial": [192, 192], "n_capacity": [640, 640],
                          "kappa": [100.0, 100.0], "mu": [0.1, 0.1], "beta": [0.75, 0.75],
                          "t_end_config": [0.4, 0.4], "t_end": [0.4, 0.2]})
    params = R.run_params(table)
    assert params == ("N = 192 (initial; 640 slots), kappa = 100, mu = 0.1, beta = 0.75, "
                      "t_end = 0.4 s")
    text = R._with_params("![Snapshots](a.png)\n\n![Energy](b.png)", "N = 5")
    assert text == "![Snapshots (N = 5)](a.png)\n\n![Energy (N = 5)](b.png)"


def test_run_params_name_the_runs_obstacles_from_their_records(tmp_path):
    """A section's runs line (and its captions) says what obstacles the runs had, read
    back from the summary as a CSV (where a run without any has an empty cell)."""
    disc = '[{"type": "disc", "x": 0.75, "y": 0.15, "r": 0.08}]'
    two = ('[{"type": "rectangle", "xmin": 0.4, "xmax": 0.5, "ymin": 0.0, "ymax": 0.2}, '
           '{"type": "polygon", "points": [[0, 0], [1, 0], [0, 1]]}]')
    assert A.obstacles_text(disc) == "disc r = 0.08 m at (0.75, 0.15)"
    assert A.obstacles_text(two) == ("rectangle x 0.4 to 0.5, y 0 to 0.2 m; "
                                     "polygon of 3 vertices")
    assert A.obstacles_text("[]") == A.obstacles_text(None) == ""
    assert A.obstacles_text("not json") == "not json"
    base = {"N": [640, 640], "kappa": [100.0, 100.0], "mu": [0.1, 0.1]}
    for cells, said in [([A.obstacles_text(disc)] * 2,
                         "obstacles: disc r = 0.08 m at (0.75, 0.15)"),
                        ([A.obstacles_text(disc), ""],
                         "obstacles: {none | disc r = 0.08 m at (0.75, 0.15)}"),
                        ([A.obstacles_text(two)] * 2, "obstacles: rectangle x 0.4 to 0.5, "
                         "y 0 to 0.2 m; polygon of 3 vertices")]:
        path = tmp_path / "summary.csv"
        pd.DataFrame({**base, "obstacle_shapes": cells}).to_csv(path, index=False)
        params = R.run_params(pd.read_csv(path))
        assert params.endswith(said)
        # the captions still cite their figures (no bracket of the text ends the caption)
        text = R._with_params("![Energy](figs/a.png)", params)
        assert re.findall(r"!\[[^\]]*\]\(([^)]*)\)", text) == ["figs/a.png"]
    pd.DataFrame({**base, "obstacle_shapes": ["", ""]}).to_csv(path, index=False)
    assert "obstacles" not in R.run_params(pd.read_csv(path))
    assert "obstacles" not in R.run_params(pd.DataFrame(base))  # a table from before


def _mixing_row(density, layout, rho1, **over):
    rho0 = (1000.0, rho1)
    row = {"point": f"density~{density}/layout~{layout}/rho1~{rho1}", "density": density,
           "layout": layout, "rho_ratio": max(rho0) / min(rho0),
           "arrangement": A.arrangement(layout, rho0), "status": "ok", "fail_kind": "",
           "t_end": 0.3, "atwood": 0.6, "fill_depth": 0.245, "spacing": 0.0408,
           "mixing_start": 0.0, "mixing_end": 0.1, "mixing_zone_start": 0.0,
           "mixing_zone_max": 0.03, "rt_alpha": np.nan, "n_fit_rt": 0,
           "t_zone_half": np.nan, "com_sep_start": 0.122, "com_sep_change": 0.0007,
           "com_dy_heavy": -0.0219, "com_dy_light": -0.0226, "U_heavy": np.nan,
           "U_light": np.nan, "froude_heavy": np.nan, "froude_light": np.nan}
    row.update(over)
    return row


def test_mixing_text_rt_not_resolved_control_and_index_from_t0(tmp_path):
    rows = [_mixing_row("number_density", "top_bottom", 4000.0),
            _mixing_row("number_density", "top_bottom", 250.0, mixing_zone_max=0.04,
                        com_sep_start=-0.122, com_sep_change=-0.0187, mixing_end=0.126),
            _mixing_row("number_density", "side_by_side", 4000.0, com_sep_start=0.0,
                        com_sep_change=-0.0219, mixing_zone_max=np.nan,
                        mixing_zone_start=np.nan)]
    path = tmp_path / "mx.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    times = np.arange(4) * 0.1
    analyses = {r["point"]: xr.Dataset({"mixing": ("time", [0.0, 0.0, 0.05, 0.0]),
                                        "max_compression": ("time", np.zeros(4))},
                                       coords={"time": times}) for r in rows}
    spec = {"kind": "mixing", "grid": {}, "options": {}}
    out = R._section_mixing({"summary": path, "spec": spec, "analyses": analyses})
    rt = out["mixing_rt_text"]
    assert "W(0) = 0 m" in rt
    assert "alpha not resolved" in rt and "2 spacings = 0.0816 m" in rt
    assert "0.03 m heavy on top against 0.04 m in the control, no larger" in rt
    assert "the separation (starting at 0.122 m) changes by 0.0007 m" in rt
    assert "| not resolved |" in out["table_rt"]
    index = out["mixing_index_text"]
    assert "the index is 0 at t = 0 in every case" in index
    assert "exactly 0 again at t = 0.3 s" in index  # an index that fell back to 0: said why
    assert "stays exactly 0 until t = 0.2 s" in index
    assert "rises no more than its stable control in `number_density` 1:4" in index
    assert "| mixing_start | mixing_end | change |" in out["table_mixing_index"]
    assert "no point" in out["mixing_froude_note"]


# ----------------------------------------------------------------- figures


def _mixing_analyses():
    s = 0.04
    out = []
    for rho1, layout in ((4000.0, "top_bottom"), (250.0, "top_bottom"),
                         (4000.0, "side_by_side")):
        x, y = _lattice(50, 6, s)
        fluid = (y > 3 * s).astype(int) if layout == "top_bottom" else (x > 1.0).astype(int)
        ys = np.stack([y, y - 0.01, y - 0.02], 1)
        ds = _record(np.repeat(x[:, None], 3, 1), ys, fluid=fluid, spacing=s, layout=layout,
                     rho0=(1000.0, rho1))
        ds.attrs["config"] = "physics: {density: number_density}\n"
        out.append((ds, A.analyse_run(ds)))
    return out


def test_mixing_figures_plot_what_their_captions_say():
    from sphlab.study import KINDS, SweepData

    pairs = _mixing_analyses()
    data = SweepData("mx", {"grid": {}}, [], [], {"interface_ratio": 4.0},
                     analyses=[an for _, an in pairs], runs=[ds for ds, _ in pairs])
    fig = plotting.fig_mixing_com(data)
    sep = {round(float(line.get_ydata()[0]), 9) for ax in fig.axes for line in ax.get_lines()}
    for _, an in pairs:
        heavy = 0 if an.attrs["fluid_rho0"][0] > an.attrs["fluid_rho0"][1] else 1
        want = float(an["com_y"].sel(fluid=heavy)[0] - an["com_y"].sel(fluid=1 - heavy)[0])
        assert round(want, 9) in sep
    caption = next(f.caption for f in KINDS["mixing"].figures if f.name == "mixing_com")
    assert "minus" in caption and "centre-of-mass height of each fluid" not in caption
    fig = plotting.fig_mixing_snapshots(data)
    width, height = fig.get_size_inches() * 150
    assert width >= 1200 and height >= 400  # legible (it was 360 x 480 px)
    circle = next(f.caption for f in KINDS["circle"].figures if f.name == "circle_snapshots")
    assert "dotted" in circle


def test_empty_froude_figure_says_so_without_log_ticks():
    summary = pd.DataFrame({"layout": ["side_by_side"], "density": ["seed"],
                            "arrangement": ["heavy right"], "rho_ratio": [4.0],
                            "froude_heavy": [np.nan], "froude_light": [np.nan]})
    from sphlab.study import SweepData

    fig = plotting.fig_mixing_froude(SweepData("mx", {"grid": {}}, [], [], {},
                                               summary=summary))
    for ax in fig.axes:
        assert ax.get_xscale() == "linear"
        assert any("nothing to plot" in t.get_text() for t in ax.texts)


def test_circle_snapshots_show_the_hashing_box_inside_the_frame():
    from sphlab.study import SweepData

    r = 0.5
    x, y = _lattice(10, 5, 0.05, x0=-0.25, y0=-0.45)
    ds = _record(x[:, None], y[:, None], fluid=np.zeros(x.size, int), rho0=(1000.0,),
                 layout="single", domain=(-r, r, -r, r), boundary="circle", circle_r_max=r)
    fig = plotting.fig_circle_snapshots(SweepData("c", {"grid": {}}, [], ["beta = 1"], {},
                                                  runs=[ds]))
    ax = fig.axes[0]
    assert ax.get_xlim()[0] < -r and ax.get_xlim()[1] > r
    assert ax.get_ylim()[0] < -r and ax.get_ylim()[1] > r


def test_validation_height_axis_reaches_the_largest_simulated_height():
    t = np.linspace(0, 0.3, 7)
    an = xr.Dataset({"H": ("time", [1.0, 1.1, 0.9, 0.8, 0.6, 0.5, 0.4]),
                     "tau": ("time", t * math.sqrt(G / 0.1))}, coords={"time": t})
    exp = pd.DataFrame({"tau": [0.5, 1.0, 2.0], "H": [0.94, 0.8, 0.5]})
    fig = plotting.validation_curves([an], ["N = 200"], exp, 0.175, "height")
    assert fig.axes[0].get_ylim()[1] >= 1.1


# ----------------------------------------------------------------- the PDF's formulas


def test_report_markdown_has_no_superscripts_or_subscripts_for_pandoc(tmp_path):
    """pandoc reads ``^...^`` as a superscript and ``~...~`` as a subscript: Eq. 2's
    ``r_kj^2)^3`` became ``r\\_kj#super[2)]3`` in the Typst. No template or section may give
    pandoc either (formulas are code spans); placeholders are filled with a plain word."""
    pytest.importorskip("pypandoc")
    import re

    from sphlab.pdf import _markdown_to_typst

    files = [ROOT / "report/template.md", *sorted((ROOT / "report/sections").glob("*.md"))]
    for md in files:
        filled = tmp_path / md.name
        filled.write_text(re.sub(r"\$[a-z_]+", "value", md.read_text()))
        typst = _markdown_to_typst(filled)
        assert "#super[" not in typst and "#sub[" not in typst, md.name
        if md.name == "template.md":
            assert "(h^2 - r_kj^2)^3" in typst  # Eq. 2 as written, in raw text


def test_the_report_states_how_few_neighbours_the_default_h_gives():
    """h = 1.3 spacings on a square lattice: the 4 nearest points (at 1 spacing) are
    within h, the diagonals (1.41) are not; the self term 1 against 4 (1 - 1/1.69)^3."""
    import pandas as pd

    from sphlab.report import _lattice_text, lattice_neighbours

    n, share = lattice_neighbours(1.3)
    assert n == 4 and share == pytest.approx(1 / (1 + 4 * (1 - 1 / 1.69) ** 3))
    n, share = lattice_neighbours(2.0)  # 4 at 1, 4 at sqrt(2); 2 spacings is not < h
    assert n == 8 and share == pytest.approx(1 / (1 + 4 * 0.75**3 + 4 * 0.5**3))
    text = _lattice_text(pd.DataFrame({"h": [0.013, 0.026], "spacing": [0.01, 0.02]}))
    assert "h = 1.3 spacings gives an interior particle 4 neighbours" in text
    assert "self term of 79% of its density" in text
    assert _lattice_text(pd.DataFrame({"N": [1]})) == ""


def test_the_stability_text_refuses_runs_of_different_dt():
    """Its sentences and limits hold for one dt and h; runs of several are refused naming
    the values, not described with the first run's (the study's check refuses them
    before)."""
    import pandas as pd

    from sphlab import report

    km = pd.DataFrame({"kappa": [10.0, 1000.0], "mu": [0.01, 0.01], "status": ["ok", "ok"],
                       "fail_kind": ["", ""], "fail_step": [-1, -1], "h": [0.065, 0.065],
                       "dt": [2.14e-3, 4.5e-4], "front_speed": [1.0, 2.0],
                       "max_compression": [0.1, 0.01], "energy_ratio_end": [0.5, 0.6]})
    with pytest.raises(ValueError, match=r"dt in \[0.00045, 0.00214\]"):
        report._stability_text(km)

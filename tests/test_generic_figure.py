"""The figure of a generic sweep (fig_metric) reads as the sweep's grid says: axes with
the grid entries' labels and units, a metric named with its unit, numeric axes
increasing, colours scaled on the stable runs, unstable runs crossed out with their value
still readable."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from sphlab import plotting
from sphlab.study import SweepData

GRID2 = {"r": {"key": "balloon.r", "values": [0.08, 0.12], "unit": "m"},
         "v": {"key": "balloon.v", "values": [0.0, -2.0], "label": "throw speed",
               "unit": "m/s"}}


def _data(grid, table, metric="max_compression"):
    spec = {"grid": grid, "options": {"metric": metric}}
    return SweepData("balloon_gen", spec, list(table["point"]), list(table["point"]),
                     {"metric": metric}, summary=table)


def _table2(values=(0.29, 0.621, 0.306, 0.582), status=("ok",) * 4):
    rows = [(0.08, 0.0), (0.08, -2.0), (0.12, 0.0), (0.12, -2.0)]  # grid order
    return pd.DataFrame({"r": [r for r, _ in rows], "v": [v for _, v in rows],
                         "point": [f"r~{r}/v~{v}" for r, v in rows],
                         "status": list(status), "max_compression": list(values)})


def test_heat_map_axes_and_colour_bar_use_the_grid_labels_and_units():
    fig = plotting.fig_metric(_data(GRID2, _table2()))
    ax, cax = fig.axes
    assert ax.get_xlabel() == "r (m)"
    assert ax.get_ylabel() == "throw speed (m/s)"
    assert "balloon.v" not in ax.get_ylabel()
    assert cax.get_ylabel().startswith("largest density deviation, max |rho/rho0 - 1| (1)")
    # numeric rows increase upward: v = -2 is drawn below v = 0
    ticks = [t.get_text() for t in ax.get_yticklabels()]
    assert ticks == ["-2", "0"]
    image = ax.get_images()[0]
    cells = np.ma.filled(image.get_array(), np.nan)
    assert cells[0, 0] == 0.621 and cells[1, 0] == 0.29  # row 0 (bottom) is v = -2
    plotting.save(fig, [])


def test_heat_map_colours_span_the_stable_runs_and_unstable_values_stay_readable():
    fig = plotting.fig_metric(_data(GRID2, _table2(values=(1.13, 358.0, 1.19, 1.15),
                                                   status=("ok", "unstable", "ok", "ok"))))
    ax = fig.axes[0]
    image = ax.get_images()[0]
    assert image.norm.vmin == 1.13 and image.norm.vmax == 1.19  # not up to 358
    texts = [t for t in ax.texts if t.get_text().startswith("358")]
    assert len(texts) == 1 and "unstable" in texts[0].get_text()
    crosses = [line for line in ax.get_lines()]
    assert crosses and all(line.get_zorder() < texts[0].get_zorder() for line in crosses)
    assert texts[0].get_bbox_patch() is not None  # a box behind it: the cross cannot hide it
    assert "crossed out: unstable" in ax.get_title()
    plotting.save(fig, [])


def test_line_plot_has_a_title_readable_y_label_and_a_stable_scale():
    grid = {"beta": {"key": "walls.beta", "values": [0.0, 0.5, 1.0], "label": "wall damping",
                     "unit": "1"}}
    table = pd.DataFrame({"beta": [0.0, 0.5, 1.0], "point": ["beta~0.0", "beta~0.5", "beta~1.0"],
                          "status": ["ok", "ok", "unstable"],
                          "energy_ratio_end": [1.13, 1.19, 358.0]})
    fig = plotting.fig_metric(_data(grid, table, "energy_ratio_end"))
    ax = fig.axes[0]
    assert ax.get_title() == "balloon_gen: energy left at the end, E(t_end)/E(0)"
    assert ax.get_ylabel() == "energy left at the end, E(t_end)/E(0) (1)"
    assert ax.get_xlabel() == "wall damping (1)"
    assert ax.get_yscale() == "log"  # 358 beside 1.13 and 1.19: decades on a log axis
    assert {"1.13", "1.19"} <= {t.get_text() for t in ax.texts}  # stable values printed
    plotting.save(fig, [])


def test_wall_curves_are_labelled_by_the_grid_entry():
    """The walls kind's energy curves: 'wall damping = 0.5', with a unit when it has
    one and none for "1" (they read 'beta = 0.5' whatever the grid said)."""
    import xarray as xr

    t = np.linspace(0.0, 1.0, 5)
    beta = [0.0, 0.5]
    sweep = xr.Dataset(
        {"kinetic": (("beta", "frame"), np.ones((2, 5))),
         "total": (("beta", "frame"), np.ones((2, 5))),
         "status": (("beta",), np.array(["ok", "ok"], dtype=object))},
        coords={"beta": beta, "time": (("beta", "frame"), np.vstack([t, t]))})
    for unit, want in (("1", "wall damping = 0.5"), ("Pa s", "wall damping = 0.5 Pa s")):
        grid = {"beta": {"key": "walls.beta", "values": beta, "label": "wall damping",
                         "unit": unit}}
        data = SweepData("w", {"grid": grid}, ["beta~0.0", "beta~0.5"], [], {}, sweep=sweep)
        fig = plotting.fig_energy_by_beta(data)
        labels = [line.get_label() for line in fig.axes[0].get_lines()]
        assert labels == [want.replace("0.5", "0"), want], labels


def test_the_snapshots_of_a_generic_sweep_tell_two_fluids_apart():
    """A run of two fluids is coloured by fluid (a legend of both), one of one fluid by
    speed (a colour bar)."""
    import matplotlib.pyplot as plt
    from test_frames_output import _run

    for n_fluids in (1, 2):
        ds = _run(n_fluids, "box")
        ds.attrs["fluid_names"] = "light, heavy"
        data = SweepData("mine", {"grid": GRID2, "snapshots": {"times": [0.0, 0.5],
                                                                "point": "p"}},
                         ["p"], ["p"], {}, snapshot_run=ds)
        fig = plotting.fig_snapshots(data)
        assert fig._suptitle.get_text().startswith("mine p: N = ")  # sweep and point, as movies
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        if n_fluids == 2:
            assert not bars and [t.get_text() for t in legends[0].get_texts()] == \
                ["light", "heavy"]
        else:
            assert len(bars) == 1 and not legends
        plt.close(fig)
    # a run of one fluid coloured by fluid (sphlab snapshot --color-by fluid) names it
    ds = _run(1, "box")
    ds.attrs["fluid_names"] = "water"
    fig = plotting.plot_snapshots(ds, [0.0], color_by="fluid")
    (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert [t.get_text() for t in legend.get_texts()] == ["water"]
    plt.close(fig)


def test_the_value_labels_of_one_parameter_stay_inside_the_axes():
    """The rightmost run's value was written rightwards, past the axes' edge."""
    import matplotlib.pyplot as plt

    grid = {"mu": {"key": "physics.mu", "values": [0.05, 0.1, 0.2, 1.0]}}
    table = pd.DataFrame({"mu": [0.05, 0.1, 0.2, 1.0],
                          "point": ["mu~0.05", "mu~0.1", "mu~0.2", "mu~1.0"], "status": "ok",
                          "kinetic_end_over_max": [0.961, 0.993, 0.465, 0.00549]})
    fig = plotting.fig_metric(_data(grid, table, "kinetic_end_over_max"))
    fig.canvas.draw()
    ax = fig.axes[0]
    box = ax.get_window_extent()
    labels = [c for c in ax.texts if c.get_text() in ("0.961", "0.993", "0.465", "0.00549")]
    assert len(labels) == 4
    for label in labels:
        extent = label.get_window_extent()
        assert box.x0 <= extent.x0 and extent.x1 <= box.x1, label.get_text()
        assert extent.y1 <= box.y1, label.get_text()
    plt.close(fig)


def test_a_metric_no_run_has_says_so_over_the_runs_values():
    """front_speed of circle runs (no dam-break front): the figure says that no run has
    a value, on an axis over the swept values (it had been empty, from -0.04 to 0.04)."""
    grid = {"n": {"key": "particles.n_particles", "values": [100, 150]}}
    table = pd.DataFrame({"n": [100, 150], "point": ["n~100", "n~150"],
                          "status": ["ok", "ok"], "front_speed": [np.nan, np.nan]})
    fig = plotting.fig_metric(_data(grid, table, "front_speed"))
    ax = fig.axes[0]
    assert any(t.get_text().startswith("no run has a value of") for t in ax.texts)
    lo, hi = ax.get_xlim()
    assert lo < 100 < 150 < hi and hi - lo < 100
    plotting.save(fig, [])


@pytest.mark.parametrize("color_by", ["speed", "fluid"])
@pytest.mark.parametrize("ncol", [1, 2, 4])
def test_snapshots_of_a_square_domain_keep_their_labels_on_the_canvas(color_by, ncol):
    """Panels of equal aspect beside a colour bar: the y label was cut at the left edge
    (constrained layout shrinks such panels but does not move them off the label)."""
    import xarray as xr
    from test_mixing_figures import text_problems

    rng = np.random.default_rng(3)
    n, nt = 120, 4
    ds = xr.Dataset({name: (("particle", "time"), rng.uniform(-0.5, 0.5, (n, nt)))
                     for name in ("x", "y", "u", "v")},
                    coords={"time": np.arange(nt) * 0.1, "particle": np.arange(n)})
    ds["fluid"] = ("particle", np.zeros(n, np.int32))
    ds.attrs.update({"domain": np.array([-0.5, 0.5, -0.5, 0.5]), "boundary": "circle",
                     "circle": np.array([0.0, 0.0, 0.5]), "scenario": "circle"})
    fig = plotting.plot_snapshots(ds, list(np.arange(ncol) * 0.1), color_by=color_by,
                                  title="slosh tilt~30.0")
    try:
        assert text_problems(fig) == []
    finally:
        plotting.save(fig, [])


def test_a_metric_no_run_has_on_a_log_axis_keeps_the_runs_in_view():
    grid = {"kappa": {"key": "physics.kappa", "values": [100.0, 1e4, 1e5]}}
    table = pd.DataFrame({"kappa": [100.0, 1e4, 1e5], "point": ["a", "b", "c"],
                          "status": ["ok"] * 3, "front_speed": [np.nan] * 3})
    fig = plotting.fig_metric(_data(grid, table, "front_speed"))
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert ax.get_xscale() == "log" and 50 < lo < 100 and 1e5 < hi < 2e5, (lo, hi)
    plotting.save(fig, [])

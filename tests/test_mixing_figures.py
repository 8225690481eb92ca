"""The figures of a mixing sweep (and the open sweep's population curves) read at any
number of panels: no text outside the canvas, panel titles that do not overlap, and curves
that coincide told apart rather than hidden."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.text as mtext
import numpy as np
import pytest
import xarray as xr

from sphlab import plotting
from sphlab.study import SweepData

LAYOUTS = ("top_bottom", "side_by_side")


def text_problems(fig):
    """Texts (tick labels as drawn) whose window extent leaves the figure, and pairs of
    panel titles that overlap."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    fb = fig.bbox

    def outside(b):
        return (b.x0 < fb.x0 - 0.5 or b.x1 > fb.x1 + 0.5 or b.y0 < fb.y0 - 0.5
                or b.y1 > fb.y1 + 0.5)

    found, ticks = [], set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                ticks.update({id(tick.label1), id(tick.label2)})  # drawn or not
            box = axis.get_tightbbox(r) if axis.get_visible() else None  # as drawn
            if box is not None and outside(box):
                found.append(("axis outside", ax.get_title()))
    for t in fig.findobj(mtext.Text):
        if id(t) in ticks or not t.get_visible() or not t.get_text():
            continue
        if outside(t.get_window_extent(r)):
            found.append(("outside", t.get_text()))
    titles = [(ax.title.get_window_extent(r), ax.get_title()) for ax in fig.axes
              if ax.get_title()]
    for i, (a, ta) in enumerate(titles):
        for b, tb in titles[i + 1:]:
            if a.overlaps(b):
                found.append(("overlap", ta, tb))
    return found


def _run(form, layout, rho1, n=40, nt=3, status="ok"):
    rng = np.random.default_rng(int(rho1) + len(form) + len(layout))
    x = rng.uniform(0.0, 2.0, (n, nt))
    y = rng.uniform(0.0, 0.25, (n, nt))
    fluid = np.repeat([0, 1], n // 2)
    ds = xr.Dataset({"x": (("particle", "time"), x), "y": (("particle", "time"), y),
                     "u": (("particle", "time"), np.zeros((n, nt))),
                     "v": (("particle", "time"), np.zeros((n, nt))),
                     "fluid": ("particle", fluid)},
                    coords={"time": np.arange(nt) * 0.025, "particle": np.arange(n)})
    ds.attrs.update({"domain": np.array([0.0, 2.0, 0.0, 0.5]), "spacing": 0.02,
                     "status": status, "density": form, "dam_break_layout": layout,
                     "fluid_rho0": np.array([1000.0, rho1]),
                     "fluid_names": "fluid 0 (bottom or left),fluid 1 (top or right)"})
    return ds


def _analysis(form, layout, rho1, nt=20):
    t = np.linspace(0.0, 0.5, nt)
    k = rho1 / 1000.0
    an = xr.Dataset({"mixing": ("time", np.clip(0.1 * k * t, 0, 1)),
                     "com_y": (("fluid", "time"), np.stack([0.1 - 0.01 * k * t,
                                                            0.2 + 0.01 * k * t])),
                     "front_heavy": ("time", 0.5 * k * t), "front_light": ("time", 0.4 * k * t),
                     "mixing_zone": ("time", 0.01 * k * t)},
                    coords={"time": t, "fluid": [0, 1]})
    an.attrs.update({"density": form, "dam_break_layout": layout, "status": "ok",
                     "fluid_rho0": np.array([1000.0, rho1]), "spacing": 0.02,
                     "fill_depth": 0.25, "run_length_heavy": 1.0})
    return an


def _data(forms, ratios, analyses=False):
    cases = [(f, lay, r) for f in forms for lay in LAYOUTS for r in ratios]
    make = _analysis if analyses else _run
    items = [make(*c) for c in cases]
    points = [f"density~{f}/layout~{lay}/rho1~{r}" for f, lay, r in cases]
    data = SweepData("mixing", {"grid": {}, "options": {}}, points, points,
                     {"interface_ratio": 4.0})
    if analyses:
        data.analyses = items
    else:
        data.runs = items
    return data


FORMS = {1: ("number_density",), 2: ("seed", "number_density")}
RATIOS = {1: [4000.0], 2: [250.0, 4000.0], 3: [500.0, 2000.0, 3000.0],
          6: [250.0, 1000.0, 1500.0, 2000.0, 4000.0, 10000.0],
          8: [250.0, 500.0, 1000.0, 1500.0, 2000.0, 4000.0, 10000.0, 20000.0]}


@pytest.mark.parametrize("nform", [1, 2])
@pytest.mark.parametrize("nratio", sorted(RATIOS))
def test_snapshot_titles_fit_their_panels(nform, nratio):
    fig = plotting.fig_mixing_snapshots(_data(FORMS[nform], RATIOS[nratio]))
    try:
        assert text_problems(fig) == []
        titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
        assert len(titles) == nform * 2 * nratio
        # the same words as the one-line title: only line breaks added
        assert all(t.replace("\n", " ").count(": t = ") == 1 for t in titles)
        assert any("number_density, side by side (lock exchange)"
                   in t.replace("\n", " ") for t in titles)
    finally:
        plotting.save(fig, [])


def test_snapshot_titles_that_fit_stay_on_one_line():
    """The quick study's grid (two ratios): the figure as before, one line a title."""
    fig = plotting.fig_mixing_snapshots(_data(FORMS[2], RATIOS[2]))
    try:
        titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
        assert titles and all("\n" not in t for t in titles)
        assert tuple(fig.get_size_inches()) == pytest.approx((12.0, 8.7))
    finally:
        plotting.save(fig, [])


@pytest.mark.parametrize("draw", ["fig_mixing_index", "fig_mixing_com", "fig_mixing_fronts",
                                  "fig_mixing_zone"])
@pytest.mark.parametrize("nform", [1, 2])
@pytest.mark.parametrize("nratio", [1, 3, 6])
def test_panels_of_curves_keep_their_text_on_the_canvas(draw, nform, nratio):
    fig = getattr(plotting, draw)(_data(FORMS[nform], RATIOS[nratio], analyses=True))
    try:
        assert text_problems(fig) == []
        if fig._suptitle is not None and nform == 2:
            assert "\n" not in fig._suptitle.get_text()  # wide enough: one line, as before
    finally:
        plotting.save(fig, [])


def test_one_formulation_suptitle_is_wrapped_not_shortened():
    fig = plotting.fig_mixing_com(_data(FORMS[1], RATIOS[3], analyses=True))
    try:
        text = fig._suptitle.get_text()
        assert "\n" in text
        assert text.replace("\n", " ") == ("falling: the heavy fluid sinks relative to the "
                                           "light; both layers settling together leave it "
                                           "unchanged")
        assert text_problems(fig) == []
    finally:
        plotting.save(fig, [])


def _open_run(n_active):
    t = np.linspace(0.0, 0.5, len(n_active))
    ds = xr.Dataset({"n_active": ("time", np.asarray(n_active, float)),
                     "mass_in": ("time", 0.2 * t * 1000), "mass_out": ("time", 0 * t)},
                    coords={"time": t})
    return ds


def test_coinciding_population_curves_are_told_apart_without_hiding_data():
    n = np.arange(300, 320)
    runs = [_open_run(n), _open_run(n), _open_run(n), _open_run(n + 50)]
    labels = ["angle = -45.0 deg", "angle = 0.0 deg", "angle = 60.0 deg", "rate 2"]
    fig = plotting.population_curves(runs, labels)
    try:
        left, right = fig.axes
        lines = left.get_lines()
        assert len(lines) == 4  # every run still drawn
        same = lines[:3]
        assert len({ln.get_marker() for ln in same}) == 3  # a shape each
        assert len({ln.get_markevery()[0] for ln in same}) == 3  # staggered along the curve
        assert all(ln.get_label().endswith("(same as 2 others)") for ln in same)
        assert all(np.array_equal(ln.get_ydata(), n) for ln in same)  # data unchanged
        assert lines[3].get_marker() in (None, "None", "", " ")  # a distinct curve: as before
        assert lines[3].get_label() == "rate 2"
        legend = [t.get_text() for t in left.get_legend().get_texts()]
        assert legend[0] == "angle = -45.0 deg (same as 2 others)"
        # right: 'in' of the first three coincide, and so do all four 'out' (zero)
        outs = [ln for ln in right.get_lines() if ": out" in ln.get_label()]
        assert all(ln.get_label().endswith("(same as 3 others)") for ln in outs)
        assert all(ln.get_linestyle() == "--" for ln in outs)  # out stays dashed
        assert text_problems(fig) == []
    finally:
        plotting.save(fig, [])


def test_distinct_population_curves_are_unchanged():
    t = np.arange(10)
    fig = plotting.population_curves([_open_run(t), _open_run(2 * t + 5)], ["a", "b"])
    try:
        labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
        assert labels == ["a", "b"]
        assert all(ln.get_marker() in (None, "None", "", " ") for ln in fig.axes[0].get_lines())
    finally:
        plotting.save(fig, [])


def test_fit_text_only_adds_line_breaks():
    parts = ["number_density, ", "side by side (lock exchange), ", "1 : 10, heavy right: ",
             "t = 0.05 s (unstable)"]
    one = "".join(parts)
    assert plotting.fit_text(parts, 100.0, 8) == one
    narrow = plotting.fit_text(parts, 1.2, 8)
    assert narrow.replace("\n", " ") == one
    assert all(plotting.text_width(line, 8) <= 1.2 for line in narrow.split("\n"))


@pytest.mark.parametrize("draw", ["fig_mixing_index", "fig_mixing_com", "fig_mixing_fronts",
                                  "fig_mixing_zone"])
def test_the_cross_of_an_unstable_run_is_in_the_legend_once(draw):
    data = _data(FORMS[1], RATIOS[3], analyses=True)
    for an in data.analyses:
        if float(np.atleast_1d(an.attrs["fluid_rho0"])[1]) != 2000.0:
            an.attrs["status"] = "unstable"
    fig = getattr(plotting, draw)(data)
    try:
        for ax in fig.axes:
            labels = [t.get_text() for t in ax.get_legend().get_texts()]
            assert labels.count(plotting.UNSTABLE_END) == 1, labels
    finally:
        plotting.save(fig, [])


def test_the_interface_panels_stay_inside_the_walls():
    """An interface within six spacings of the floor is drawn from the floor up, not from
    below it."""
    runs = []
    for form in ("seed", "number_density"):
        ds = _run(form, "top_bottom", 4000.0)
        ds["y"].values[:] = np.where(ds["fluid"].values[:, None] == 0, 0.02, 0.06)
        ds["rho"] = (("particle", "time"), np.full(ds["x"].shape, 1000.0))
        ds["rho0"] = ("particle", np.where(ds["fluid"].values == 0, 1000.0, 4000.0))
        runs.append(ds)
    data = SweepData("mixing", {"grid": {}, "options": {}}, [], [], {"interface_ratio": 4.0})
    data.runs = runs
    fig = plotting.fig_mixing_interface(data)
    try:
        panels = [ax for ax in fig.axes if ax.get_xlabel() == "x (m)"]
        assert panels
        for ax in panels:
            lo, hi = ax.get_ylim()
            assert lo >= 0.0 and hi <= 0.5, (lo, hi)
    finally:
        plotting.save(fig, [])

"""Movie frames: the blitted frames equal a full redraw of every frame, pixel for pixel."""

import json

import numpy as np
import pytest
import xarray as xr

from sphlab import movie
from sphlab.plotting import draw_boundary, scatter_frame


def _run(n_fluids: int, boundary: str) -> xr.Dataset:
    """Six frames of 200 particles moving inside the domain (as walls and open boundaries
    keep them), one obstacle."""
    rng = np.random.default_rng(7)
    n, n_t = 200, 6
    x = np.clip(rng.random((n, 1)) + 0.15 * np.arange(n_t) * rng.standard_normal((n, 1)),
                0.0, 1.0)
    y = np.clip(rng.random((n, 1)) - 0.1 * np.arange(n_t), 0.0, 1.0)
    if boundary == "circle":
        x, y = x - 0.5, y - 0.5
    x[3, 2] = np.nan  # an inactive particle (open boundaries)
    ds = xr.Dataset(
        {"x": (("particle", "time"), x), "y": (("particle", "time"), y),
         "u": (("particle", "time"), rng.random((n, n_t))),
         "v": (("particle", "time"), rng.random((n, n_t))),
         "fluid": ("particle", np.arange(n) % n_fluids)},
        coords={"time": np.linspace(0.0, 0.5, n_t)})
    ds.attrs.update(domain=np.array([-0.5, 0.5, -0.5, 0.5]) if boundary == "circle"
                    else np.array([0.0, 1.0, 0.0, 1.0]),
                    scenario="test", boundary=boundary, circle_r_max=0.5,
                    obstacles=json.dumps([{"type": "disc", "x": 0.2, "y": 0.1, "r": 0.1}]))
    return ds


def _full_redraw(ds, color_by, title):
    """The reference: clear the axes and draw everything anew for each frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xmin, xmax, ymin, ymax = (float(v) for v in ds.attrs["domain"])
    fig = plt.figure(figsize=(8, 6), dpi=80)
    ax = fig.add_axes(movie.PLOT_AXES)
    size = max(0.5, 6000.0 / ds.sizes["particle"])
    vmax = None
    if color_by == "speed":
        vmax = float(np.nanpercentile(np.hypot(ds["u"].values, ds["v"].values), 99.5))
    out = []
    for i in range(ds.sizes["time"]):
        ax.clear()
        sc = scatter_frame(ax, ds, i, color_by=color_by, size=size, vmax=vmax)
        if i == 0:
            movie.draw_key(fig, ds, color_by, sc)
        draw_boundary(ax, ds.attrs, lw=2)
        pad = 0.02 * (xmax - xmin)
        ax.set_xlim(xmin - pad, xmax + pad)
        ax.set_ylim(ymin - pad, ymax + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{title}  t = {float(ds['time'][i]):.3f} s  (colour: {color_by})")
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return out


@pytest.mark.parametrize("n_fluids,color_by,boundary", [
    (1, "speed", "box"), (3, "fluid", "box"), (2, "fluid", "circle"), (1, "speed", "circle")])
def test_blitted_frames_equal_full_redraw(n_fluids, color_by, boundary):
    ds = _run(n_fluids, boundary)
    frames = list(movie._frames(ds, 100, color_by, title="sweep point"))
    reference = _full_redraw(ds, color_by, "sweep point")
    assert len(frames) == len(reference) == ds.sizes["time"]
    for k, (a, b) in enumerate(zip(frames, reference)):
        assert np.array_equal(a, b), f"frame {k}: {np.any(a != b, axis=2).sum()} pixels differ"
    assert not np.array_equal(frames[0], frames[-1])  # the particles did move


def _snapshot_figure(n_particles: int):
    from sphlab import plotting

    rng = np.random.default_rng(3)
    pos = rng.random((n_particles, 2))
    ds = xr.Dataset(
        {"x": (("particle", "time"), pos[:, :1]), "y": (("particle", "time"), pos[:, 1:]),
         "u": (("particle", "time"), np.ones((n_particles, 1))),
         "v": (("particle", "time"), np.zeros((n_particles, 1))),
         "fluid": ("particle", np.arange(n_particles) % 2)},
        coords={"time": [0.0]})
    ds.attrs.update(domain=np.array([0.0, 1.0, 0.0, 1.0]), scenario="test")
    return plotting.snapshot_grid([ds, ds], ["a", "b"], [0.0])


def test_save_rasterizes_particles_in_pdf_only(tmp_path):
    """PNG: the same bytes as a plain savefig (with the same metadata). PDF: the particles as one image per
    scatter instead of one marker drawing per particle; the text stays text."""
    import matplotlib

    from sphlab import plotting

    n = 5000
    with matplotlib.rc_context({"pdf.compression": 0}):  # readable content streams
        fig = _snapshot_figure(n)
        fig.savefig(tmp_path / "plain.png", dpi=150,  # runs the layout engine as save does
                    metadata=plotting.file_metadata("plain.png"))
        fig.set_layout_engine("none")
        fig.savefig(tmp_path / "plain.pdf", dpi=150)
        plotting.save(_snapshot_figure(n), [tmp_path / "a.png", tmp_path / "a.pdf"])
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "plain.png").read_bytes()
    plain, pdf = (tmp_path / "plain.pdf").read_bytes(), (tmp_path / "a.pdf").read_bytes()
    assert plain.count(b" Do") >= 2 * n  # a marker per particle and panel
    assert pdf.count(b"/Subtype /Image") == 4  # 2 panels x 2 fluids
    assert pdf.count(b" Do") < 20
    assert b"/Subtype /Image" not in plain
    assert pdf.count(b"TJ") == plain.count(b"TJ") > 0  # the same text, as text


def test_sweep_runs_are_read_lazily(tmp_path):
    """A figure reads only the frames it draws: load_sweep_data leaves the runs on disk."""
    from sphlab import study

    ds = xr.Dataset({"x": (("particle", "time"), np.arange(12.0).reshape(3, 4))},
                    coords={"time": np.arange(4.0)})
    ds.to_netcdf(tmp_path / "r.nc")
    spec = {"scenario": "dam_break", "grid": {"k": {"key": "physics.kappa",
                                                     "values": [1.0]}}}
    data = study.load_sweep_data("s", spec, {"runs": [str(tmp_path / "r.nc")]})
    x = data.runs[0]["x"].variable
    assert not x._in_memory
    assert data.runs[0]["x"].isel(time=2).values.tolist() == [2.0, 6.0, 10.0]
    data.runs[0].close()


@pytest.mark.parametrize("color_by", ["fluid", "speed"])
def test_movie_frames_have_a_key(color_by):
    """A frame coloured by fluid names each fluid's colour; one coloured by speed has a
    colour bar of |v| from 0 to the movie's vmax."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphlab.plotting import fluid_color

    ds = _run(3 if color_by == "fluid" else 1, "box")
    ds.attrs["fluid_names"] = "water, oil"  # no name for fluid 2
    fig = plt.figure()
    ax = fig.add_axes(movie.PLOT_AXES)
    sc = scatter_frame(ax, ds, 0, color_by=color_by, vmax=2.0)
    movie.draw_key(fig, ds, color_by, sc)
    if color_by == "fluid":
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == ["water", "oil", "fluid 2"]
        assert [h.get_color() for h in legend.legend_handles] == \
            [fluid_color(f) for f in range(3)]
    else:
        (_, cax) = fig.axes
        assert cax.get_ylabel().startswith("|v|") and cax.get_ylim() == (0.0, 2.0)
    plt.close(fig)


@pytest.mark.parametrize("names", ["fluid 0 (bottom or left), fluid 1 (top or right)",
                                   "water, a_very_long_name_without_any_space_in_it"])
def test_the_fluid_legend_of_a_movie_frame_fits_in_the_frame(names):
    """The study's own fluid names (and one name with no space to break at) are wrapped
    and, if need be, set smaller so that the legend ends inside the 640 px frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = _run(2, "box")
    ds.attrs["fluid_names"] = names
    fig = plt.figure(figsize=(8, 6), dpi=80)
    ax = fig.add_axes(movie.PLOT_AXES)
    sc = scatter_frame(ax, ds, 0, color_by="fluid")
    movie.draw_key(fig, ds, "fluid", sc)
    fig.canvas.draw()
    (legend,) = fig.legends
    box = legend.get_window_extent()
    assert box.x0 >= ax.get_window_extent().x1 and box.x1 <= 640, (box, names)
    # the names are unchanged but for line breaks
    assert ["".join(t.get_text().split()) for t in legend.get_texts()] == \
        ["".join(n.split()) for n in names.split(",")]
    assert all("\n" in t.get_text() for t in legend.get_texts()[1:])
    plt.close(fig)


def test_the_speed_scale_of_a_movie_is_finite_when_no_particle_moves_or_is_left():
    ds = _run(1, "box")
    top = np.nanpercentile(np.hypot(ds["u"].values, ds["v"].values), 99.5)
    assert movie.speed_scale(ds) == pytest.approx(top) and top > 0
    for fill in (0.0, np.nan):
        still = ds.copy(deep=True)
        still["u"][:] = fill
        still["v"][:] = fill
        assert movie.speed_scale(still) == 1.0


def test_a_snapshot_says_what_run_it_is_and_if_it_failed():
    """The figure's title names the scenario and its parameters, and an unstable run says
    so; the colour bar shows when faster particles lie beyond its top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphlab.plotting import plot_snapshots, run_title

    ds = _run(1, "box")
    ds.attrs.update(n_initial=200, kappa=100.0, mu=0.1, beta=0.75, dt=0.001)
    assert run_title(ds.attrs) == ("test: N = 200, kappa = 100, mu = 0.1, beta = 0.75, "
                                   "dt = 0.001 s")
    ds.attrs.update(status="unstable", unstable_step=87, unstable_reason="density: rho/rho0")
    assert run_title(ds.attrs).endswith(" - UNSTABLE at step 87 (density)")
    ds["u"][5, :] = 50.0  # one particle far beyond the 99.5th percentile
    fig = plot_snapshots(ds, [0.0, 0.5], color_by="speed")
    assert fig._suptitle.get_text().replace("\n", " ").endswith("UNSTABLE at step 87 (density)")
    (bar,) = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bar._colorbar.extend == "max"
    plt.close(fig)


def test_an_open_side_is_drawn_dashed_not_as_a_wall():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    draw_boundary(ax, {"domain": [0.0, 2.0, 0.0, 0.5], "open_sides": "left,right",
                       "obstacles": "[]"})
    styles = {tuple(map(tuple, p.get_xy())): p.get_linestyle() for p in ax.patches}
    assert styles[((0.0, 0.5), (0.0, 0.0))] == styles[((2.0, 0.0), (2.0, 0.5))] == "--"
    assert styles[((0.0, 0.0), (2.0, 0.0))] == styles[((2.0, 0.5), (0.0, 0.5))] == "solid"
    plt.close(fig)
    fig, ax = plt.subplots()  # a closed box: one rectangle, as before
    draw_boundary(ax, {"domain": [0.0, 1.0, 0.0, 1.0], "open_sides": "none"})
    assert len(ax.patches) == 1
    plt.close(fig)


def test_the_gif_preview_halves_a_frame_by_the_mean_of_2_by_2_blocks():
    """Every second pixel lost most one-pixel particles and the strokes of the text; the
    block mean keeps a trace of each (rounded to the nearest level)."""
    frame = np.zeros((4, 6, 3), np.uint8)
    frame[1, 1] = 255  # a one-pixel particle at an odd pixel: striding dropped it
    frame[2:4, 4:6] = [10, 20, 31]
    small = movie.half_size(frame)
    assert small.shape == (2, 3, 3) and small.dtype == np.uint8
    assert small[0, 0].tolist() == [64, 64, 64]  # (255 + 3 x 0) / 4, rounded
    assert small[1, 2].tolist() == [10, 20, 31] and small[0, 2].tolist() == [0, 0, 0]
    assert movie.half_size(np.zeros((5, 7, 3), np.uint8)).shape == (2, 3, 3)  # odd: cropped

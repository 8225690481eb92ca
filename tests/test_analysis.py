"""Analysis functions on hand-made run records with known answers."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from sphlab import analysis as A


def _record(x, y, u=None, v=None, *, fluid=None, mass=None, rho=None, rho0=1000.0,
            times=None, spacing=0.01, domain=(0.0, 1.0, 0.0, 1.0), g=(0.0, -9.81), **attrs):
    """A minimal run record: x, y (N, T) arrays."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n, nt = x.shape
    times = np.arange(nt) * 0.1 if times is None else np.asarray(times, float)
    zeros = np.zeros((n, nt))
    ds = xr.Dataset(
        {
            "x": (("particle", "time"), x), "y": (("particle", "time"), y),
            "u": (("particle", "time"), zeros if u is None else np.asarray(u, float)),
            "v": (("particle", "time"), zeros if v is None else np.asarray(v, float)),
            "rho": (("particle", "time"), np.full((n, nt), rho0) if rho is None else rho),
            "mass": ("particle", np.ones(n) if mass is None else np.asarray(mass, float)),
            "rho0": ("particle", np.full(n, rho0)),
            "fluid": ("particle", np.zeros(n, int) if fluid is None else np.asarray(fluid)),
            "fixed": ("particle", np.zeros(n, np.int8)),
        },
        coords={"time": times, "particle": np.arange(n)},
    )
    ds.attrs.update({"domain": np.array(domain), "g": np.array(g), "spacing": spacing,
                     "dt": 1e-3, "status": "ok", "unstable_step": -1, "N": n, **attrs})
    return ds


def _front_record(U=2.0, a=0.1, s=0.005, nt=6):
    """A layer of fluid on the floor, filling [0, a + U t], plus one spray particle."""
    times = np.linspace(0, 0.2, nt)
    n_max = int(round((a + U * times[-1]) / s)) * 4
    xs = np.full((n_max + 1, nt), np.nan)
    ys = np.full((n_max + 1, nt), np.nan)
    for i, t in enumerate(times):
        xf = a + U * t
        gx, gy = np.meshgrid(np.arange(s / 2, xf, s), np.arange(s / 2, 4 * s, s))
        k = gx.size
        xs[:k, i], ys[:k, i] = gx.ravel(), gy.ravel()
        xs[k:-1, i], ys[k:-1, i] = xs[0, i], ys[0, i]  # unused particles parked at the wall
        xs[-1, i], ys[-1, i] = min(xf + 0.2, 0.99), 0.002  # detached spray ahead
    return _record(xs, ys, times=times, spacing=s, dam_break_width=a, dam_break_height=2 * a)


def test_a_front_that_stays_on_one_cell_edge_has_speed_zero_not_round_off():
    """Three frames or more past 1.25 a on one cell edge: the least-squares slope is
    round-off (3.84e-15 m/s was reported as a speed); the front did not move."""
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]) * 0.37
    edge = 0.3 + 0.1 * np.float64(1) / 3.0  # a value whose sums round
    an = xr.Dataset({"front": ("time", np.array([0.1, 0.11, edge, edge, edge, edge, edge]))},
                    coords={"time": t},
                    attrs={"dam_break_width": 0.1, "domain": np.array([0.0, 1.0, 0.0, 1.0])})
    assert np.polyfit(t[2:], an["front"].values[2:], 1)[0] != 0.0  # what a fit alone gives
    assert A.front_speed(an) == 0.0


def test_front_position_known_speed_ignores_spray():
    U, a, s = 2.0, 0.1, 0.005
    ds = _front_record(U, a, s)
    xf = A.front_position(ds).values
    exact = a + U * ds["time"].values
    assert np.all(np.abs(xf - exact) <= 2 * s + 1e-12)  # within one cell of 2 s
    an = A.analyse_run(ds)
    assert A.front_speed(an) == pytest.approx(U, rel=0.05)
    assert np.allclose(an["Z"], xf / a)
    assert np.allclose(an["T"], ds["time"] * np.sqrt(2 * 9.81 / a))


def test_column_height_of_a_known_column():
    s = 0.01
    gx, gy = np.meshgrid(np.arange(s / 2, 0.1, s), np.arange(s / 2, 0.3, s))
    x = np.repeat(gx.ravel()[:, None], 2, axis=1)
    y = np.stack([gy.ravel(), 0.5 * gy.ravel()], axis=1)  # column halves its height
    ds = _record(x, y, spacing=s)
    h = A.column_height(ds).values
    assert h[0] == pytest.approx(0.3, abs=2 * s)
    assert h[1] == pytest.approx(0.15, abs=2 * s)


def test_energies_known_values():
    x = np.array([[0.5], [0.2]])
    y = np.array([[0.3], [0.1]])
    u = np.array([[1.0], [0.0]])
    v = np.array([[0.0], [-2.0]])
    ds = _record(x, y, u, v, mass=[2.0, 3.0])
    e = A.energies(ds)
    assert float(e["kinetic"][0]) == pytest.approx(0.5 * 2 * 1 + 0.5 * 3 * 4)
    assert float(e["potential"][0]) == pytest.approx(9.81 * (2 * 0.3 + 3 * 0.1))
    assert float(e["internal"][0]) == 0.0  # rho = rho0
    assert float(e["total"][0]) == pytest.approx(7.0 + 9.81 * 0.9)
    rho = np.array([[1100.0], [1000.0]])
    e = A.energies(_record(x, y, u, v, mass=[2.0, 3.0], rho=rho, kappa=100.0))
    assert float(e["internal"][0]) == pytest.approx(2 * 100 * (np.log(1.1) + 1 / 1.1 - 1))


def test_compressibility_known_values():
    x = np.zeros((3, 1)) + 0.5
    rho = np.array([[1000.0], [1100.0], [950.0]])
    c = A.compressibility(_record(x, x, rho=rho))
    assert float(c["max_compression"][0]) == pytest.approx(0.1)
    assert float(c["mean_compression"][0]) == pytest.approx(0.05)


def test_compressibility_leaves_out_fixed_particles_and_empty_slots():
    """An obstacle's particles (their density no pressure relaxes) and empty slots are not
    the fluid's density deviation: the cylinder of the tunnel gave 0.449 where the fluid
    never exceeded 0.201."""
    x = np.zeros((5, 2)) + 0.5
    rho = np.array([[1000.0, 1020.0], [1100.0, 990.0], [1450.0, 1450.0], [np.nan, 3000.0],
                    [950.0, 1000.0]])
    ds = _record(x, x, rho=rho)
    ds["fixed"].values[2] = 1
    ds["active"] = (("particle", "time"), np.array([[1, 1], [1, 1], [1, 1], [0, 0], [1, 1]],
                                                   np.int8))
    c = A.compressibility(ds)
    assert c["max_compression"].values == pytest.approx([0.1, 0.02], abs=1e-12)
    assert c["mean_compression"].values == pytest.approx([0.05, 0.01], abs=1e-12)


def test_mixing_index_separated_and_mixed():
    s = 0.01
    cell = 0.04  # 4 s
    gx, gy = np.meshgrid(np.arange(s / 2, 1.0, s), np.arange(s / 2, 0.4, s))
    x, y = gx.ravel(), gy.ravel()
    separated = (x > 0.48).astype(int)  # the split at 0.48 = 12 cells falls on a cell edge
    mixed = ((np.round((x - s / 2) / s) + np.round((y - s / 2) / s)) % 2).astype(int)
    for fluid, expected in ((separated, 0.0), (mixed, 1.0)):
        ds = _record(x[:, None], y[:, None], fluid=fluid, spacing=s)
        assert float(A.mixing_index(ds, cell=cell)[0]) == pytest.approx(expected, abs=1e-12)
    # half the cells mixed, half pure: index 1/2
    half = np.where(x < 0.48, mixed, 1)
    ds = _record(x[:, None], y[:, None], fluid=half, spacing=s)
    assert float(A.mixing_index(ds, cell=cell)[0]) == pytest.approx(0.48, abs=1e-12)


def test_centre_of_mass_height_per_fluid():
    x = np.full((4, 1), 0.5)
    y = np.array([[0.1], [0.3], [0.6], [0.8]])
    ds = _record(x, y, fluid=[0, 0, 1, 1], mass=[1, 3, 1, 1])
    com = A.centre_of_mass_height(ds)
    assert float(com.sel(fluid=0)[0]) == pytest.approx((0.1 + 0.9) / 4)
    assert float(com.sel(fluid=1)[0]) == pytest.approx(0.7)


def test_compare_with_experiment_known_offset_and_shift():
    T = np.linspace(0, 4, 81)
    exp_T = np.array([0.5, 1.0, 2.0, 3.0])
    exp_Z = 1 + 1.5 * exp_T
    r = A.compare_with_experiment(T, 1 + 1.5 * T + 0.1, exp_T, exp_Z)
    assert r["rms"] == pytest.approx(0.1) and r["n"] == 4
    # a simulation running 0.2 ahead in T matches once delayed by 0.2
    r = A.compare_with_experiment(T, 1 + 1.5 * (T + 0.2), exp_T, exp_Z, shift=0.2)
    assert r["rms"] == pytest.approx(0.0, abs=1e-12)
    # points outside the simulated range are skipped
    r = A.compare_with_experiment(T[:21], 1 + 1.5 * T[:21], exp_T, exp_Z)
    assert r["n"] == 2


def test_sweep_dataset_dims_and_padding():
    runs, keys = [], []
    for kappa in (10.0, 100.0):
        for mu in (0.1, 1.0):
            nt = 3 if kappa == 100.0 and mu == 1.0 else 5  # one run stopped early
            ds = _record(np.full((2, nt), 0.5), np.full((2, nt), 0.5), spacing=0.01,
                         times=np.arange(nt) * 0.1, kappa=kappa, mu=mu)
            if nt == 3:
                ds.attrs.update(status="unstable", unstable_step=2)
            runs.append(A.analyse_run(ds))
            keys.append((kappa, mu))
    sw = A.sweep_dataset(runs, keys, ["kappa", "mu"])
    assert set(sw["kinetic"].dims) == {"frame", "kappa", "mu"}
    assert sw.sizes == {"frame": 5, "kappa": 2, "mu": 2}
    assert np.isnan(sw["total"].sel(kappa=100.0, mu=1.0).values[-1])
    assert np.isnan(sw["time"].sel(kappa=100.0, mu=1.0).values[-1])
    assert str(sw["status"].sel(kappa=100.0, mu=1.0).values) == "unstable"


def test_sweep_dataset_keeps_units_and_has_no_gaps_from_other_runs():
    """An unstable run's last frame falls between the saved frames of the others (its
    failing step): the stable runs' curves must not get NaN there, and every variable
    keeps its units and long name."""
    runs, keys = [], []
    for beta, times in ((0.0, [0.0, 0.1, 0.2, 0.3]), (1.0, [0.0, 0.1, 0.137])):
        ds = _record(np.full((2, len(times)), 0.5), np.full((2, len(times)), 0.5),
                     times=times, beta=beta)
        if len(times) == 3:
            ds.attrs.update(status="unstable", unstable_step=137)
        runs.append(A.analyse_run(ds))
        keys.append((beta,))
    sw = A.sweep_dataset(runs, keys, ["beta"])
    stable = sw.sel(beta=0.0)
    assert np.isfinite(stable["kinetic"].values).all()
    assert np.allclose(stable["time"].values, [0.0, 0.1, 0.2, 0.3])
    unstable = sw.sel(beta=1.0)
    assert np.allclose(unstable["time"].values[:3], [0.0, 0.1, 0.137])
    assert np.isnan(unstable["kinetic"].values[3])  # padded only after its last frame
    for name in ("kinetic", "total", "max_compression", "mixing", "front"):
        assert sw[name].attrs["units"] == runs[0][name].attrs["units"], name
        assert sw[name].attrs["long_name"] == runs[0][name].attrs["long_name"], name
    assert sw["time"].attrs["units"] == "s"


def _record_with_series(times, g_x, n_active, mass_in, **attrs):
    """A run record with the per-frame series a real record carries as coordinates."""
    nt = len(times)
    ds = _record(np.full((2, nt), 0.5), np.full((2, nt), 0.5), times=times, **attrs)
    series = {"step": ("1", "time step number", np.arange(nt) * 50),
              "g_x": ("m s-2", "external acceleration along x at t", g_x),
              "n_active": ("1", "number of particles (active slots)", n_active),
              "mass_in": ("kg m-1", "mass emitted by sources since t = 0", mass_in)}
    for name, (units, long_name, values) in series.items():
        ds = ds.assign_coords({name: ("time", np.asarray(values))})
        ds[name].attrs = {"units": units, "long_name": long_name}
    return ds


def test_sweep_dataset_keeps_each_runs_per_frame_series():
    """g_x, n_active, mass_in (coordinates on time in a run's analysis) are each run's
    own in the sweep, on (swept dims, frame), NaN after a run's last frame, with their
    units; the swept coordinate names the config key it set."""
    still = _record_with_series([0.0, 0.1, 0.2], [0.0, 0.0, 0.0], [10, 10, 10],
                                [0.0, 0.0, 0.0])
    shaken = _record_with_series([0.0, 0.1], [0.0, 1.5], [10, 12], [0.0, 0.4])
    shaken.attrs.update(status="unstable", unstable_step=100)
    runs = [A.analyse_run(still), A.analyse_run(shaken)]
    assert {"step", "g_x", "n_active", "mass_in"} <= set(runs[1].coords)
    grid = {"shake": {"key": "forcing.shake_amplitude.0", "values": [0.0, 3.0],
                      "unit": "m s-2"}}
    sw = A.sweep_dataset(runs, [(0.0,), (3.0,)], ["shake"], grid)
    for name in ("step", "g_x", "n_active", "mass_in", "time", "kinetic"):
        assert sw[name].dims == ("shake", "frame"), name
        if name != "time":
            assert sw[name].attrs["units"] == runs[1][name].attrs["units"], name
        assert sw[name].attrs["long_name"] == runs[1][name].attrs["long_name"], name
    # a run's time is CF's time coordinate (as in its record); the sweep's, a series on
    # (run, frame) padded with NaN, is not an axis: plain seconds
    assert runs[1]["time"].attrs["standard_name"] == "time"
    assert runs[1]["time"].attrs["units"] == "seconds since 2000-01-01 00:00:00"
    assert sw["time"].attrs["units"] == "s"
    assert np.allclose(sw["g_x"].sel(shake=3.0).values[:2], [0.0, 1.5])
    assert np.isnan(sw["g_x"].sel(shake=3.0).values[2])  # padded after its last frame
    assert np.allclose(sw["g_x"].sel(shake=0.0).values, 0.0)
    assert np.allclose(sw["n_active"].sel(shake=3.0).values[:2], [10, 12])
    assert np.allclose(sw["mass_in"].sel(shake=3.0).values[:2], [0.0, 0.4])
    assert np.allclose(sw["step"].sel(shake=0.0).values, runs[0]["step"].values)
    assert sw["shake"].attrs == {"long_name": "forcing.shake_amplitude.0 (swept)",
                                 "units": "m s-2"}


def test_sweep_dataset_swept_coordinate_without_a_unit_has_its_key():
    runs = [A.analyse_run(_record(np.full((2, 2), 0.5), np.full((2, 2), 0.5), mu=mu))
            for mu in (0.1, 1.0)]
    sw = A.sweep_dataset(runs, [(0.1,), (1.0,)], ["mu"],
                         {"mu": {"key": "physics.mu", "values": [0.1, 1.0]}})
    assert sw["mu"].attrs == {"long_name": "physics.mu (swept)"}


def test_predicted_kappa_limit():
    assert A.predicted_kappa_limit(0.02, 1e-4) == pytest.approx(200.0**2)
    assert A.predicted_mu_limit(0.02, 1e-4) == pytest.approx(1000 * 4e-4 / 1e-3)


def test_parse_point_is_the_study_parser():
    from sphlab import study

    assert A.parse_point is study.parse_point
    assert A.parse_point("layout~top_bottom/rho_heavy~2000.0", typed=True) == {
        "layout": "top_bottom", "rho_heavy": 2000.0}


def test_report_numbers_come_from_the_tables(tmp_path):
    """build_report fills every placeholder from the CSVs (change a number, it changes),
    one section per sweep from its kind's template."""
    from sphlab import report

    km = pd.DataFrame({"kappa": [10.0, 10.0, 1e5, 1e5], "mu": [0.1, 1.0, 0.1, 1.0],
                       "point": ["kappa~10.0/mu~0.1", "kappa~10.0/mu~1.0",
                                 "kappa~100000.0/mu~0.1", "kappa~100000.0/mu~1.0"],
                       "status": ["ok", "ok", "unstable", "unstable"],
                       "fail_kind": ["", "", "cfl", "cfl"], "fail_step": [-1, -1, 40, 50],
                       "h": 0.0164, "dt": 1e-4, "front_speed": [2.1, 1.9, np.nan, np.nan],
                       "max_compression": [0.4, 0.3, 0.9, 0.9],
                       "energy_ratio_end": [0.6, 0.4, 3.0, 3.0]})
    bt = pd.DataFrame({"beta": [0.0, 1.0], "status": ["ok", "ok"],
                       "energy_ratio_end": [0.3, 0.77]})
    mx = pd.DataFrame({"point": ["density~seed/layout~top_bottom/rho_heavy~2000.0",
                                 "density~seed/layout~side_by_side/rho_heavy~2000.0"],
                       "density": ["seed", "seed"], "layout": ["top_bottom", "side_by_side"],
                       "arrangement": ["heavy on top", "heavy right"],
                       "rho_ratio": [2.0, 2.0], "atwood": [1 / 3, 1 / 3],
                       "status": ["ok", "unstable"], "fail_kind": ["", "energy"],
                       "t_end": [2.0, 0.57], "mixing_end": [0.321, 0.1],
                       "fill_depth": [0.25, 0.25], "mixing_zone_max": [0.0987, np.nan],
                       "t_zone_half": [np.nan, np.nan], "rt_alpha": [0.0234, np.nan],
                       "U_heavy": [np.nan, 0.4], "U_light": [np.nan, 0.5],
                       "froude_heavy": [np.nan, 0.45], "froude_light": [np.nan, 0.6]})
    val = pd.DataFrame({"N": [2000], "status": ["ok"], "rms_Z_raw": [0.0812],
                        "rms_Z_shifted": [0.2], "rms_H_raw": [0.04], "rms_H_shifted": [0.06],
                        "n_Z_raw": [15], "n_H_raw": [17]})
    paths = {}
    for name, df in (("km", km), ("bt", bt), ("mx", mx), ("val", val),
                     ("summary", pd.concat([km, bt]))):
        paths[name] = tmp_path / f"{name}.csv"
        df.to_csv(paths[name], index=False)
    tpl = tmp_path / "t.md"
    tpl.write_text("$n_runs runs\n$sections\n")
    sections = tmp_path / "sections"
    sections.mkdir()
    (sections / "validation.md").write_text("$validation_sentences\n![f]($figdir/$sweep/x.png)\n")
    (sections / "stability.md").write_text("$stability_sentences\n")
    (sections / "walls.md").write_text("$beta_sentences\n")
    (sections / "mixing.md").write_text("$mixing_sentences\n$mixing_diverged\n$table_rt\n"
                                        "$table_lock\n$mixing_lock_text\n"
                                        "$table_mixing_index\n")
    grid_km = {"kappa": {"key": "physics.kappa", "values": [10.0, 1e5]},
               "mu": {"key": "physics.mu", "values": [0.1, 1.0]}}
    sweeps = [
        {"name": "km", "spec": {"kind": "stability", "grid": grid_km,
                                "options": {"kappa_slice_mu": 0.1, "mu_slice_kappa": 10.0}},
         "summary": paths["km"]},
        {"name": "bt", "spec": {"kind": "walls",
                                "grid": {"beta": {"key": "walls.beta", "values": [0.0, 1.0]}}},
         "summary": paths["bt"]},
        {"name": "mx", "spec": {"kind": "mixing", "grid": {
            "layout": {"key": "dam_break.layout", "values": ["top_bottom"]},
            "rho_heavy": {"key": "fluids.1.rho0", "values": [2000.0]}}},
         "summary": paths["mx"], "analyses": {}},
        {"name": "val", "spec": {"kind": "validation", "grid": {
            "n": {"key": "particles.n_particles", "values": [2000]}}},
         "summary": paths["val"], "validation": paths["val"]},
    ]
    out = report.build_report(tpl, tmp_path / "r.md", summary_csv=paths["summary"],
                              sweeps=sweeps, settings={"figdir": "figs"},
                              sections_dir=sections)
    text = out.read_text()
    assert "0.0812" in text and "are met for the front and met for the height" in text
    assert "2 of the 4 runs" in text and "Reason `cfl`: 2 runs, at kappa in {1e+05}" in text
    assert "Beyond the sound-speed limit c dt / h = 1 (kappa > 2.69e+04): 2 of 2 runs" in text
    assert "0.7" in text and "0.23" in text  # energy lost at beta = 0 and beta = 1
    assert "`seed`: 1 of 2 cases ran to the end" in text
    assert "| seed | side_by_side | heavy right | 1:2 | 0.57 | energy |" in text  # diverged
    assert "0.321" in text and "0.0987" in text and "0.0234" in text  # Rayleigh-Taylor
    assert "0.45 (-10 %)" in text and "0.6 (+20 %)" in text  # Froude vs Benjamin's 1/2
    assert "U_light/U_heavy = 1.25" in text
    assert report.cited_figures(out) == ["figs/val/x.png"]
    assert text.startswith("6 runs")
    # sections in the order of the kinds: validation first, then stability, walls, mixing
    assert text.index("0.0812") < text.index("2 of the 4 runs") < text.index("0.321")


def test_snapshot_panels_share_one_speed_scale_with_a_colour_bar():
    """Every speed panel of a snapshot grid uses the same colour limits (the 99.5th
    percentile of the shown speeds), and the figure has one colour bar with units."""
    from sphlab import plotting

    rng = np.random.default_rng(1)
    x, y = rng.uniform(0.1, 0.9, (2, 200, 3))
    runs = [_record(x, y, u=rng.normal(0, scale, (200, 3)), v=rng.normal(0, scale, (200, 3)))
            for scale in (1.0, 10.0)]  # one slow run, one fast run
    times = [float(t) for t in runs[0]["time"].values[:2]]
    fig = plotting.snapshot_grid(runs, ["slow", "fast"], times, color_by="speed")
    limits = {c.get_clim() for ax in fig.axes for c in ax.collections
              if c.get_array() is not None}
    assert len(limits) == 1
    vmax = plotting.shared_speed_limit(runs, times)
    assert limits == {(0.0, vmax)}
    bars = [ax for ax in fig.axes if ax.get_ylabel().startswith("speed")]
    assert len(bars) == 1 and "m s" in bars[0].get_ylabel()


def test_energy_axes_turn_logarithmic_when_values_span_decades():
    from sphlab import plotting

    assert plotting.spans_decades([1.0, 2.0, 5e5])
    assert not plotting.spans_decades([1.0, 2.0, 50.0])
    assert not plotting.spans_decades([np.nan, 0.0, -3.0, 4.0])


def test_run_summary_has_the_mass_rule_and_energy_check_of_the_record():
    ds = _record(np.full((2, 3), 0.5), np.full((2, 3), 0.5), mass_rule="seed",
                 energy_check="off")
    row = A.run_summary(A.analyse_run(ds))
    assert (row["mass_rule"], row["energy_check"]) == ("seed", "off")
    assert row["n_fluids"] == 1 and row["mixing_end"] == 0.0  # one fluid: no mixing
    two = _record(np.full((2, 3), 0.5), np.full((2, 3), 0.5), fluid=np.array([0, 1]))
    assert A.run_summary(A.analyse_run(two))["n_fluids"] == 2


def test_run_summary_names_the_code_and_machine_that_made_the_run():
    made = {"sphlab_version": "0.9.1", "git_commit": "abc123", "sphlab_source_sha256": "f" * 64,
            "date_created": "2026-12-24T16:00:00Z", "cpu_model": "AMD EPYC",
            "cpu_target": "znver5", "numba_threads": 2}
    an = A.analyse_run(_record(np.full((2, 3), 0.5), np.full((2, 3), 0.5), **made))
    assert {k: an.attrs[f"run_{k}"] for k in made} == made
    assert "sphlab_version" not in an.attrs  # the analysis's own code is in its history
    row = A.run_summary(an)
    assert {k: row[k] for k in made} == {k: str(v) for k, v in made.items()}
    old = A.run_summary(A.analyse_run(_record(np.full((2, 3), 0.5), np.full((2, 3), 0.5))))
    assert all(old[k] == "" for k in made)  # a record from before provenance: empty cells


def _methods(tmp_path, rows):
    """The real report template filled from a study summary of ``rows`` (one generic
    sweep per distinct ``sweep``), written under tmp_path/elsewhere/analysis/."""
    from sphlab import report

    root = Path(__file__).resolve().parents[1]
    summary = pd.DataFrame(rows)
    summary["h"], summary["spacing"] = 0.013, 0.01
    folder = tmp_path / "elsewhere" / "analysis"
    folder.mkdir(parents=True)
    sweeps = []
    for name, grp in summary.groupby("sweep", sort=False):
        path = folder / name / "summary.csv"
        path.parent.mkdir()
        grp.to_csv(path, index=False)
        grid = {"beta": {"key": "walls.beta", "values": grp["beta"].tolist()}}
        sweeps.append({"name": name, "spec": {"kind": "generic", "grid": grid}, "summary": path})
    summary.to_csv(folder / "summary.csv", index=False)
    sections = tmp_path / "sections"
    sections.mkdir()
    (sections / "generic.md").write_text("$generic_sentences\n")
    out = report.build_report(root / "report" / "template.md", tmp_path / "r.md",
                              summary_csv=folder / "summary.csv", sweeps=sweeps,
                              settings={}, sections_dir=sections)
    text = out.read_text()
    return " ".join(text[:text.index("Definitions used below")].split()), folder


def test_report_methods_state_the_runs_mass_rule_and_energy_check(tmp_path):
    """Seed masses and no energy check: the Methods say so, not the defaults; the
    numbers are said to come from the analysis folder the study really used."""
    rows = [{"sweep": "walls", "point": f"beta~{b}", "beta": b, "status": "ok",
             "energy_ratio_end": r, "mass_rule": "seed", "energy_check": "off"}
            for b, r in ((0.5, 1.03), (1.0, 1.16))]
    text, folder = _methods(tmp_path, rows)
    assert "normalised so the mean initial density" not in text
    assert "In every run masses are the seed's m = rho0 A / N" in text
    assert "`particles.mass: seed`" in text
    assert "exceeds `stability.max_energy_growth`" not in text
    assert "No run checks the total energy" in text
    assert "can only decay" not in text
    assert "not energy-conserving" in text
    assert "E(t_end)/E(0) from 1.03 to 1.16" in text
    assert f"analysis outputs in `{folder}/`" in text and "`results/analysis" not in text


def test_report_methods_list_settings_that_differ_per_sweep(tmp_path):
    rows = [{"sweep": "dam", "point": f"beta~{b}", "beta": b, "status": s,
             "energy_ratio_end": r, "mass_rule": "normalize",
             "energy_check": "on (max growth 1.5, every 10 steps)"}
            for b, s, r in ((0.5, "ok", 1.05), (0.75, "ok", 1.12), (1.0, "unstable", 1.6))]
    rows += [{"sweep": "shaken", "point": "beta~0.75", "beta": 0.75, "status": "ok",
              "energy_ratio_end": 3.0, "mass_rule": "seed",
              "energy_check": "off (time-dependent forcing)"}]
    text, _ = _methods(tmp_path, rows)
    assert ("In `dam` masses are normalised so the mean initial density of each fluid "
            "equals its rho0 (`particles.mass: normalize`); in `shaken` masses are the "
            "seed's m = rho0 A / N") in text
    assert "exceeds `stability.max_energy_growth` x its initial value" in text
    assert "on (max growth 1.5, every 10 steps) in `dam`" in text
    assert "off (time-dependent forcing) in `shaken`" in text
    # the measured ratios: stable runs in a closed box without forcing only
    assert "E(t_end)/E(0) from 1.05 to 1.12" in text


def test_report_counts_and_changes_read_as_english():
    from sphlab.report import _from_to, plural

    assert (plural(1, "run"), plural(2, "run"), plural(0, "case")) == ("1 run", "2 runs",
                                                                      "0 cases")
    assert _from_to("the front speed", 2.5204, 2.5196, "m/s") == \
        "leaves the front speed at 2.52 m/s"
    assert _from_to("the maximum compression", 0.982, 0.343) == \
        "changes the maximum compression from 0.982 to 0.343"
    # no value at either end: said so, not "from n/a to n/a m/s"
    assert _from_to("the front speed", float("nan"), float("nan"), "m/s") == \
        "gives no value of the front speed at either end"
    assert _from_to("the front speed", float("nan"), float("nan"), "m/s",
                    "has no fitted front speed") == "has no fitted front speed"
    assert "n/a" not in _from_to("the front speed", 2.1, float("nan"), "m/s")


def _pool_record(scenario):
    """A full pool (no column): the floor-level construction would give the far wall."""
    gx, gy = np.meshgrid(np.arange(0.005, 1.0, 0.01), np.arange(0.005, 0.3, 0.01))
    x = np.repeat(gx.ravel()[:, None], 3, 1)
    y = np.repeat(gy.ravel()[:, None], 3, 1)
    attrs = {"Conventions": "CF-1.11", "history": "2026-01-01T00:00:00Z created by sphlab run"}
    if scenario is not None:
        attrs["scenario"] = scenario
    return _record(x, y, **attrs)


def test_analysis_of_another_scenario_has_no_dam_break_variables():
    """A balloon (circle, jet, tunnel) has no dam-break front: its analysis omits front,
    height and their scaled forms and says why; the dam break keeps them."""
    an = A.analyse_run(_pool_record("balloon"))
    assert not set(A.DAM_BREAK_VARIABLES) & set(an.variables)
    assert "scenario balloon has no dam-break column" in an.attrs["comment"]
    assert np.isnan(A.front_speed(an))  # the summary's front_speed is NaN, not an error
    row = A.run_summary(an)
    assert np.isnan(row["front_speed"]) and np.isnan(row["H_max"])
    dam = A.analyse_run(_pool_record("dam_break"))
    assert {"front", "height", "front_particles"} <= set(dam.variables)
    assert "comment" not in dam.attrs
    assert "front" in A.analyse_run(_pool_record(None))  # a record naming no scenario


def test_a_column_as_wide_as_the_box_has_no_front():
    """The two-fluid layers and lock exchange fill the tank's length: their front was the
    far wall (2.0 m, Z = 1 all run), their H above 1. Left out, and the comment says why;
    a column narrower than the box keeps them."""
    full = _pool_record("dam_break")
    full.attrs["dam_break_width"] = 1.0  # the box is 1 m wide
    an = A.analyse_run(full)
    assert not set(A.DAM_BREAK_VARIABLES) & set(an.variables)
    assert "fills the box's width" in an.attrs["comment"]
    narrow = _pool_record("dam_break")
    narrow.attrs["dam_break_width"] = 0.5
    assert "front" in A.analyse_run(narrow)


def test_analysis_files_carry_conventions_and_history():
    """Per-run analyses and sweep.nc are CF-style: the records' Conventions, and a history
    that continues the record's (the per-run file) or says what stacked them (sweep.nc)."""
    runs = [A.analyse_run(_pool_record("balloon")) for _ in range(2)]
    an = runs[0]
    assert an.attrs["Conventions"] == "CF-1.11"
    first, line = an.attrs["history"].splitlines()
    assert first == "2026-01-01T00:00:00Z created by sphlab run"
    assert "analysed (sphlab.analysis.analyse_run) by sphlab" in line
    sweep = A.sweep_dataset(runs, [(0.1,), (0.2,)], ["r"])
    assert sweep.attrs["Conventions"] == "CF-1.11"
    assert "stacked the analyses of 2 runs on (r, frame)" in sweep.attrs["history"]
    assert "no dam-break column" in sweep.attrs["comment"]
    assert "front" not in sweep and "kinetic" in sweep


def test_the_fluid_coordinate_names_the_fluids():
    """com_y and com_x on (fluid, time): the fluid ids had no long_name or units."""
    gx, gy = np.meshgrid(np.arange(0.005, 1.0, 0.01), np.arange(0.005, 0.3, 0.01))
    x = np.repeat(gx.ravel()[:, None], 2, 1)
    y = np.repeat(gy.ravel()[:, None], 2, 1)
    fluid = (gy.ravel() > 0.15).astype(np.int32)
    ds = _record(x, y, fluid=fluid, fluid_names="light,heavy")
    com = A.centre_of_mass_height(ds)
    assert list(com["fluid"].values) == [0, 1]
    assert com["fluid"].attrs == {"long_name": "fluid id (0 = light; 1 = heavy)", "units": "1"}


def test_run_summary_gives_the_kinetic_energy_left_against_its_largest():
    """Two particles of 1 kg moving at u(t) = 0, 2, 1, 0.5 m/s (one frame a time): KE = u^2
    a frame (two halves of m u^2), largest 4 J m-1 at t = 0.1 s, 0.25 at the end, so
    1/16 of it left; a run still at rest has no ratio."""
    u = np.array([[0.0, 2.0, 1.0, 0.5]] * 2)
    row = A.run_summary(A.analyse_run(_record(np.full((2, 4), 0.5), np.full((2, 4), 0.5), u=u)))
    assert row["kinetic_end"] == pytest.approx(0.25, rel=1e-12)
    assert row["kinetic_max"] == pytest.approx(4.0, rel=1e-12) and row["t_kinetic_max"] == 0.1
    assert row["kinetic_end_over_max"] == pytest.approx(1 / 16, rel=1e-12)
    still = A.run_summary(A.analyse_run(_record(np.full((2, 3), 0.5), np.full((2, 3), 0.5))))
    assert still["kinetic_end"] == 0.0 and np.isnan(still["kinetic_end_over_max"])


def test_run_summary_says_whether_the_run_has_a_front():
    assert A.run_summary(A.analyse_run(_pool_record("dam_break")))["has_front"] is True
    assert A.run_summary(A.analyse_run(_pool_record("balloon")))["has_front"] is False

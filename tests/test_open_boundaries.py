"""Sources, outflow removal and the varying population of the run record."""

import numpy as np
import pytest

import sphlab
from sphlab.boundaries.obstacles import count_inside_moving, obstacle_arrays
from sphlab.scenarios import all_obstacles


@pytest.fixture(scope="module")
def tunnel(tmp_path_factory):
    path = tmp_path_factory.mktemp("tunnel") / "tunnel.nc"
    cfg = sphlab.load_config("config/scenarios/tunnel.yaml", [
        "particles.n_particles=1200", "particles.max_particles=1800", "time.t_end=3.0",
        "time.save_every=20"])
    result = sphlab.simulate(cfg, path)
    assert result.status == "ok", result.reason
    ds = sphlab.open_run(path).load()
    return cfg, ds


def test_tunnel_population_stays_within_its_cap(tunnel):
    cfg, ds = tunnel
    n = ds["n_active"].values
    assert ds.sizes["particle"] == 1800  # the record's layout is the capacity
    assert n.max() <= 1800 and n.min() > 0
    act = ds["active"].values.astype(bool)
    assert np.array_equal(act.sum(axis=0), n)
    assert np.all(np.isnan(ds["x"].values[~act])) and np.all(np.isfinite(ds["x"].values[act]))


def test_tunnel_mass_flux_in_equals_out_on_average_once_steady(tunnel):
    cfg, ds = tunnel
    t = ds["time"].values
    half = t.size // 2
    rate_in = (ds.mass_in.values[-1] - ds.mass_in.values[half]) / (t[-1] - t[half])
    rate_out = (ds.mass_out.values[-1] - ds.mass_out.values[half]) / (t[-1] - t[half])
    s = float(ds.attrs["spacing"])
    m = float(ds["mass"].values[~ds["fixed"].values.astype(bool)][0])
    per_row = round(cfg.domain.height / s)
    expected = m * per_row * cfg.params.inflow_speed / s  # one row of mass per s / U
    assert rate_in == pytest.approx(expected, rel=0.02)
    assert rate_out == pytest.approx(rate_in, rel=0.10)


def test_no_fluid_particle_enters_the_cylinder(tunnel):
    cfg, ds = tunnel
    discs, verts, offsets, _ = obstacle_arrays(all_obstacles(cfg))
    fixed = ds["fixed"].values.astype(bool)
    for i in range(ds.sizes["time"]):
        x = ds["x"].isel(time=i).values
        y = ds["y"].isel(time=i).values
        ok = np.isfinite(x)
        assert count_inside_moving(x[ok], y[ok], fixed[ok], discs, verts, offsets) == 0
    # the fixed particles never move
    assert np.all(ds["x"].values[fixed] == ds["x"].values[fixed][:, :1])


def test_jet_respects_the_cap_and_counts_what_it_could_not_seed(tmp_path):
    cfg = sphlab.load_config("config/scenarios/jet.yaml", [
        "particles.n_particles=600", "particles.max_particles=900", "jet.rate=500",
        "time.t_end=1.0", "time.save_every=25"])
    path = tmp_path / "jet.nc"
    assert sphlab.simulate(cfg, path).status == "ok"
    with sphlab.open_run(path) as ds:
        n = ds["n_active"].values
        assert n[0] < n[-1] <= 900
        assert n[-1] > 900 - 10 and ds.attrs["source_skipped"] > 0  # a whole row or none
        assert ds.attrs["energy_check"].startswith("off")


def test_jet_rate_that_cannot_be_met_is_a_config_error():
    with pytest.raises(sphlab.ConfigError) as err:
        sphlab.setup(sphlab.load_config("config/scenarios/jet.yaml", ["jet.rate=1e6"]))
    assert err.value.path == "jet.rate"


def test_jet_needs_a_cap():
    with pytest.raises(sphlab.ConfigError) as err:
        sphlab.load_config("config/scenarios/jet.yaml", ["particles.max_particles=null"])
    assert err.value.path == "particles.max_particles"

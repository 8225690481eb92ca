"""The run record's storage (compression, chunks, lossless values), fluid flags and time."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import netCDF4
import numpy as np
import pytest

import sphlab
from sphlab.io import COMPRESSION, RunWriter, flag_meanings
from sphlab.particles import Particles

TWO_FLUIDS = ["particles.n_particles=200", "time.t_end=0.02", "dam_break.layout=top_bottom",
              "fluids=[{name: light water, rho0: 1000}, {name: héavy/oil, rho0: 2000}]"]


def _checker_problems(path: Path, tmp_path: Path) -> list[str]:
    exe = (shutil.which("compliance-checker")
           or str(Path(sys.executable).parent / "compliance-checker"))
    if not os.path.exists(exe):
        pytest.fail("compliance-checker is not installed (it is in the [test] extra)")
    report = tmp_path / "cf.json"
    subprocess.run([exe, "-t", "cf:1.11", "-c", "strict", "-f", "json", "-o", str(report),
                    str(path)], capture_output=True, text=True)
    result = json.loads(report.read_text())["cf:1.11"]
    problems = [m for pri in ("high_priorities", "medium_priorities", "low_priorities")
                for item in result[pri] for m in item["msgs"]]
    if result["scored_points"] != result["possible_points"] and not problems:
        problems = ["scored points below possible points"]
    return problems


def test_flag_meanings_are_cf_words():
    assert flag_meanings(["water"]) == "water"
    assert flag_meanings(["light water", "héavy", "a/b"]) == "light_water heavy a_b"
    assert flag_meanings(["", "%%"]) == "fluid_0 fluid_1"
    # distinct after sanitising, even where the suffixed word is itself taken
    words = flag_meanings(["a_b_2", "a b", "a_b"]).split()
    assert len(set(words)) == 3
    import re
    for word in flag_meanings(["日本", "x+y@z.w-v", "tab\there"]).split():
        assert re.fullmatch(r"[A-Za-z0-9_\-.+@]+", word), word


def test_fluid_flags_and_cf_clean_with_awkward_names(tmp_path):
    out = tmp_path / "two.nc"
    sphlab.simulate(sphlab.load_config(None, TWO_FLUIDS), out)
    with netCDF4.Dataset(out) as ds:
        fluid = ds["fluid"]
        assert fluid.flag_values.tolist() == [0, 1]
        assert fluid.flag_values.dtype == fluid.dtype
        assert fluid.flag_meanings == "light_water heavy_oil"
        assert set(np.unique(fluid[:])) == {0, 1}
    assert _checker_problems(out, tmp_path) == []


def test_checker_sees_a_bad_flag_meaning(tmp_path):
    out = tmp_path / "bad.nc"
    sphlab.simulate(sphlab.load_config(None, TWO_FLUIDS), out)
    with netCDF4.Dataset(out, "a") as ds:
        ds["fluid"].flag_meanings = "light wa!ter"
    assert any("flag" in p for p in _checker_problems(out, tmp_path))


def test_variables_compressed_but_the_time_series_and_frames_chunked_by_frame(tmp_path):
    """Every variable compressed but the time series (uncompressed, in fixed chunks of
    SERIES_CHUNK frames: a chunk that is rewritten in place, see sphlab.io)."""
    from sphlab.io import SERIES_CHUNK

    out = tmp_path / "run.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=200",
                                              "time.t_end=0.02"]), out)
    with netCDF4.Dataset(out) as ds:
        n = ds.dimensions["particle"].size
        series = [name for name, var in ds.variables.items() if var.dimensions == ("time",)]
        assert sorted(series) == ["g_x", "g_y", "mass_in", "mass_out", "n_active", "step",
                                  "time"]
        for name, var in ds.variables.items():
            filters = var.filters()
            if name in series:
                assert not filters["zlib"] and not filters["shuffle"], name
                assert var.chunking() == [SERIES_CHUNK], name
                continue
            assert filters["zlib"] and filters["shuffle"], name
            assert filters["complevel"] == COMPRESSION["complevel"], name
            if var.dimensions == ("particle", "time"):
                assert var.chunking() == [n, 1], name


def _random_particles(rng, n):
    p = Particles.create(rng.uniform(0, 1, n), rng.uniform(0, 1, n),
                         u=rng.normal(size=n), v=rng.normal(size=n),
                         mass=rng.uniform(0.1, 1, n), rho0=1000.0,
                         fluid=rng.integers(0, 3, n), fixed=rng.integers(0, 2, n))
    p.rho[:] = rng.normal(1000, 50, n)
    return p


def test_values_round_trip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(14)
    n = 300
    p = _random_particles(rng, n)
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, np.finfo(float).max,
                        np.finfo(float).tiny, 1.0 + 2.0**-52])
    written = {name: [] for name in ("x", "y", "u", "v", "rho", "active")}
    path = tmp_path / "rt.nc"
    with RunWriter(path, p, {"fluid_names": "a,b,c"}) as w:
        for frame in range(5):
            for name in ("x", "y", "u", "v", "rho"):
                arr = getattr(p, name)
                arr[:] = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
                arr[:special.size] = rng.permutation(special)
                written[name].append(arr.copy())
            p.active[:] = rng.integers(0, 2, n)
            written["active"].append(p.active.copy())
            w.write_frame(frame * 7, frame * 0.125, p, g=(0.0, -9.81), flux=(frame, 0.5))
        w.close()
    with netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        for name, frames in written.items():
            got = ds[name][:]
            want = np.stack(frames, axis=1)
            assert got.dtype == want.dtype, name
            assert np.array_equal(got.view(np.uint8), want.view(np.uint8)), name
        for name in ("mass", "rho0", "fluid", "fixed"):
            want = getattr(p, name).astype(ds[name].dtype)
            assert np.array_equal(ds[name][:].view(np.uint8), want.view(np.uint8)), name
        assert ds["time"][:].tolist() == [0.0, 0.125, 0.25, 0.375, 0.5]
        assert ds["step"][:].tolist() == [0, 7, 14, 21, 28]
        assert ds["fluid"].flag_meanings == "a b c"


def test_time_axis_in_seconds_with_open_run_and_cf_units(tmp_path):
    out = tmp_path / "run.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.02", "time.save_every=5"]), out)
    with sphlab.open_run(out) as ds:
        t = ds["time"].values
        assert t.dtype == np.float64
        np.testing.assert_allclose(t, ds["step"].values * ds.attrs["dt"], rtol=1e-12)
        assert ds["time"].attrs["units"].startswith("seconds since")
        assert "decode_times=False" in ds["time"].attrs["comment"]
    # CF's "<unit> since <date>" is what makes a plain open_dataset decode datetimes
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert np.issubdtype(ds["time"].dtype, np.datetime64)


def test_rho_long_name_and_comment_follow_the_density_formulation(tmp_path):
    import netCDF4

    for name, words in (("seed", "(seed Eq. 2)"), ("number_density", "number-density form")):
        out = tmp_path / f"{name}.nc"
        sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                                  "time.t_end=0.005",
                                                  f"physics.density={name}"]), out)
        with netCDF4.Dataset(out) as ds:
            assert words in ds["rho"].long_name, ds["rho"].long_name
            assert words.strip("()") in ds.getncattr("comment")
            assert ds.getncattr("density_formulation") == name


def test_info_gives_the_particles_of_an_open_run_not_its_slots(tmp_path):
    import netCDF4

    from sphlab.io import summarize

    out = tmp_path / "t.nc"
    sphlab.simulate(sphlab.load_config(str(Path(__file__).resolve().parents[1] / "config" / "scenarios"
                                         / "tunnel.yaml"), [
        "particles.n_particles=400", "particles.max_particles=700", "time.t_end=0.1",
        "time.save_every=10"]), out)
    with netCDF4.Dataset(out) as ds:
        n = ds["n_active"][:]
    line = next(ln for ln in summarize(out).splitlines() if ln.startswith("  particles"))
    assert (f"{n[0]} in the first frame, {n.min()} .. {n.max()} over the frames, in 700 "
            "slots") in line, line
    closed = tmp_path / "d.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.005"]), closed)
    with netCDF4.Dataset(closed) as ds:
        slots = ds.dimensions["particle"].size
    assert f"particles     {slots}  fluids" in summarize(closed)


def test_info_names_a_time_dependent_forcing_and_the_obstacles(tmp_path):
    import netCDF4

    from sphlab.io import summarize

    out = tmp_path / "s.nc"
    sphlab.simulate(sphlab.load_config(str(Path(__file__).resolve().parents[1] / "config"
                                           / "scenarios" / "showcase.yaml"),
                                       ["particles.n_particles=300", "time.t_end=0.3"]), out)
    with netCDF4.Dataset(out) as ds:
        gx = ds["g_x"][:]
        assert ds["active"].flag_meanings == "empty_slot particle"
        assert ds["fixed"].flag_meanings == "moving fixed"
    text = summarize(out)
    assert f"g_x {gx.min():.4g} .. {gx.max():.4g}" in text, text
    assert "obstacles     2: disc, polygon" in text, text
    closed = tmp_path / "d.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.005"]), closed)
    text = summarize(closed)
    assert "obstacles     none" in text and "time-dependent" not in text

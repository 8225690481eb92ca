import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import sphlab
from sphlab.cli import main

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
TINY = ["--set", "particles.n_particles=200", "--set", "time.t_end=0.02", "--quiet"]


def test_run_and_info(tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY]) == 0
    assert out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name != "run.nc"]  # no temp files left
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "status        ok" in text and "dam_break" in text
    with sphlab.open_run(out) as ds:
        assert ds.sizes["particle"] == ds.attrs["N"]
        assert list(ds["x"].dims) == ["particle", "time"]
        assert ds["particle"].attrs["cf_role"] == "trajectory_id"
        assert ds["time"].attrs["units"].startswith("seconds since")
        for name in ("x", "y", "u", "v", "rho", "mass", "rho0", "fluid", "fixed"):
            assert ds[name].attrs["units"] and ds[name].attrs["long_name"]
        for key in ("kappa", "mu", "beta", "h", "dt", "g", "domain", "N", "scenario",
                    "mass_rule", "config", "sphlab_version", "Conventions", "featureType",
                    "title", "history", "status", "density_formulation"):
            assert key in ds.attrs, key
        assert ds.attrs["density_formulation"] == "seed"
        assert ds.attrs["title"].endswith("(2D SPH, seed method)")
        cfg = sphlab.config_from_dict(__import__("yaml").safe_load(ds.attrs["config"]))
        assert cfg.particles.n_particles == 200
        assert np.all(np.isfinite(ds["rho"].values))


def test_set_overrides_reach_the_file(tmp_path):
    out = tmp_path / "k.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY, "--set", "physics.kappa=250",
                 "--set", "walls.beta=0.3", "--set", "time.dt=1e-4"]) == 0
    with sphlab.open_run(out) as ds:
        assert (ds.attrs["kappa"], ds.attrs["beta"], ds.attrs["dt"]) == (250.0, 0.3, 1e-4)


@pytest.mark.parametrize(
    "override, key",
    [
        ("physics.kapa=3", "physics.kapa"),  # unknown key
        ("particles.h=-0.1", "particles.h"),
        ("physics.kappa=0", "physics.kappa"),
        ("physics.kappa=-5", "physics.kappa"),
        ("walls.beta=1.5", "walls.beta"),
        ("walls.beta=-0.1", "walls.beta"),
        ("time.dt=0", "time.dt"),
        ("time.dt=-1e-4", "time.dt"),
        ("scenario=volcano", "scenario"),
        ("physics.mu=abc", "physics.mu"),
        ("time.save_every=0", "time.save_every"),
        ("dam_break.width=2", "dam_break.width"),
        ("particles.mass=heavy", "particles.mass"),
        ("physics.gravity=[1]", "physics.gravity"),
        ("particles.h_factor=1.0", "particles.h_factor"),
        ("particles.h=0.001", "particles.h"),  # smaller than the lattice spacing
        ("obstacles=[{type: disc, x: 0.99, y: 0.5, r: 0.1}]", "obstacles.0"),
        ("fluids=[{name: a, rho0: 1000}, {name: a, rho0: 2000}]", "fluids.1.name"),
        ("fluids=[{name: a, rho0: 1000}, {name: b, rho0: 2000}]", "fluids"),  # b unused
        ("forcing.shake_frequency=0", "forcing.shake_frequency"),
        # a repeated vertex, a bow tie: not simple polygons
        ("obstacles=[{type: polygon, points: [[0.6, 0.02], [0.8, 0.02], [0.8, 0.02], "
         "[0.7, 0.12]]}]", "obstacles.0.points"),
        ("obstacles=[{type: polygon, points: [[0.1, 0.1], [0.5, 0.4], [0.5, 0.1], "
         "[0.1, 0.3]]}]", "obstacles.0.points"),
        ("obstacles=[{type: rectangle, xmin: 0, xmax: 1, ymin: 0, ymax: 1}]", "obstacles"),
        ("time.t_end=1e-5", "time.t_end"),  # shorter than one (default) time step
        ("domain.xmax=1e5", "domain"),  # billions of bins
        ("particles.spacing=2", "particles.spacing"),  # wider than the box
    ],
)
def test_bad_config_names_the_field_and_writes_nothing(tmp_path, capsys, override, key):
    out = tmp_path / "bad.nc"
    assert main(["run", CONFIG, "-o", str(out), "--set", override, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"config error: {key}:" in err and "expected" in err
    assert list(tmp_path.iterdir()) == []


def test_bad_config_file_unknown_section(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("scenario: dam_break\nphysic:\n  kappa: 3\n")
    assert main(["run", str(cfg), "-o", str(tmp_path / "x.nc")]) == 2
    assert "physic: got" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_unstable_run_exit_code_and_status(tmp_path, capsys):
    out = tmp_path / "u.nc"
    code = main(["run", CONFIG, "-o", str(out), "--set", "particles.n_particles=200",
                 "--set", "physics.kappa=1e6", "--set", "time.dt=1e-3", "--quiet"])
    assert code == 3
    assert "UNSTABLE" in capsys.readouterr().err
    with sphlab.open_run(out) as ds:
        assert ds.attrs["status"] == "unstable"
        assert ds.attrs["unstable_step"] >= 0 and ds.attrs["unstable_reason"]


def test_interrupted_run_leaves_no_file(tmp_path, monkeypatch):
    import sphlab.simulation as sim

    calls = {"n": 0}

    def interrupted(real):  # a Ctrl-C during the 5th step (or stretch of steps)
        def boom(*args):
            calls["n"] += 1
            if calls["n"] == 5:
                raise KeyboardInterrupt
            return real(*args)
        return boom

    for name in ("pair_forces", "run_steps"):  # the loop's own steps, compiled stretches
        monkeypatch.setattr(sim, name, interrupted(getattr(sim, name)))
    out = tmp_path / "int.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY]) == 130
    assert calls["n"] == 5
    assert list(tmp_path.iterdir()) == []


def test_sigterm_leaves_no_file(tmp_path):
    """SIGTERM (a SLURM time limit, a cancelled job) removes the partial record and
    exits 143, as Ctrl-C does with 130."""
    out = tmp_path / "term.nc"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sphlab", "run", CONFIG, "-o", str(out), "--quiet",
         "--threads", "1", "--set", "particles.n_particles=400", "--set", "time.t_end=100"],
        stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):  # until the temporary record exists (the run is under way)
            if list(tmp_path.glob(".term.nc.*.tmp")):
                break
            time.sleep(0.1)
        else:
            pytest.fail("the run never started writing")
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "terminated" in err
    assert list(tmp_path.iterdir()) == []


def test_keys_of_an_unknown_scenario(capsys):
    assert main(["keys", "--scenario", "volcano"]) == 2
    assert "--scenario: got 'volcano'; expected one of" in capsys.readouterr().err


def test_snapshot_errors_and_atomic_output(tmp_path, capsys):
    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY]) == 0
    junk = tmp_path / "junk.nc"
    junk.write_text("not netCDF")
    assert main(["snapshot", str(junk), "-o", str(tmp_path / "j.png")]) == 1
    assert "is not a sphlab run record" in capsys.readouterr().err
    assert main(["snapshot", str(run), "-o", str(tmp_path / "n.png"), "--times", "nan"]) == 2
    assert "--times: got nan" in capsys.readouterr().err
    fig = tmp_path / "new" / "dir" / "f.png"  # parent directories are made
    assert main(["snapshot", str(run), "-o", str(fig), "--times", "0", "99"]) == 0
    assert "after the last saved frame" in capsys.readouterr().err
    assert fig.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [
        "f.png", "junk.nc", "r.nc"]


@pytest.mark.parametrize("scenario, sets, want, absent", [
    ("circle", [], ["boundary      circle of radius 0.5 m centred at (0, 0)",
                    "(the hashing box)"], ["sources", "fixed"]),
    ("jet", ["particles.max_particles=400", "jet.rate=100"],
     ["boundary      walls\n", "particles emitted, 0 skipped (no free slot), 400 slots"],
     ["fixed"]),
    ("tunnel", ["particles.max_particles=600"],
     ["open sides: left,right", "particles emitted", "fixed         8 particles"], []),
])
def test_info_names_the_boundary_sources_and_fixed_particles(tmp_path, capsys, scenario,
                                                             sets, want, absent):
    """sphlab info said nothing of a circle's radius (only its hashing box), a jet's
    sources or the tunnel's open sides and fixed particles."""
    out = tmp_path / "run.nc"
    cfg = str(ROOT / "config" / "scenarios" / f"{scenario}.yaml")
    args = ["--set", "particles.n_particles=300", "--set", "time.t_end=0.02", "--quiet"]
    assert main(["run", cfg, "-o", str(out), *args, *sum((["--set", s] for s in sets), [])]) == 0
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert all(w in text for w in want), text
    assert not any(f"  {w}" in text for w in absent), text


def test_info_on_missing_file(capsys, tmp_path):
    assert main(["info", str(tmp_path / "nope.nc")]) == 2


def test_keys_and_scenarios_listing(capsys):
    assert main(["keys"]) == 0
    out = capsys.readouterr().out
    for key in ("physics.kappa", "walls.beta", "particles.h_factor", "time.save_every",
                "dam_break.width"):
        assert key in out
    assert main(["scenarios"]) == 0
    assert "dam_break" in capsys.readouterr().out


def test_console_script_module_entry(tmp_path):
    out = tmp_path / "m.nc"
    proc = subprocess.run([sys.executable, "-m", "sphlab", "run", CONFIG, "-o", str(out), *TINY],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert out.exists()


@pytest.mark.parametrize("what", ["record", "analysis", "sweep"])
def test_cf_compliance_checker_has_no_failures(tmp_path, what):
    """The run record, its analysis (a per-run time series on CF's time axis) and a
    sweep's dataset each pass `compliance-checker -t cf:1.11` (strict)."""
    import sphlab

    exe = shutil.which("compliance-checker") or str(Path(sys.executable).parent / "compliance-checker")
    if not os.path.exists(exe):
        pytest.fail("compliance-checker is not installed (it is in the [test] extra)")
    out = tmp_path / "cf.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY]) == 0
    if what != "record":
        with sphlab.open_run(out) as ds:
            an = sphlab.analysis.analyse_run(ds.load())
        sphlab.write_dataset(an, tmp_path / "an.nc")
        out = tmp_path / "an.nc"
        if what == "sweep":
            _, stacked = sphlab.analysis.sweep_outputs(
                [str(out)], ["beta~0.5"], ["beta"], "mine",
                {"beta": {"key": "walls.beta", "values": [0.5]}})
            out = sphlab.write_dataset(stacked, tmp_path / "sweep.nc")
    report = tmp_path / "cf.json"
    subprocess.run([exe, "-t", "cf:1.11", "-c", "strict", "-f", "json", "-o", str(report),
                    str(out)], capture_output=True, text=True)
    result = json.loads(report.read_text())["cf:1.11"]
    problems = [m for pri in ("high_priorities", "medium_priorities", "low_priorities")
                for item in result[pri] for m in item["msgs"]]
    assert result["scored_points"] == result["possible_points"], problems
    assert problems == []


def _key_table(readme: str) -> str:
    """The README's key table: the run of consecutive table lines holding
    `physics.kappa` (a blank line would end the table in the rendered page)."""
    lines = readme.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("| `physics.kappa`"))
    start, stop = at, at
    while start > 0 and lines[start - 1].startswith("|"):
        start -= 1
    while stop + 1 < len(lines) and lines[stop + 1].startswith("|"):
        stop += 1
    return "\n".join(lines[start:stop + 1])


def _readme_lists(table: str, key: str) -> bool:
    """Whether the key table names `key` in its first column, as itself or, in a row
    that names another key of its section, as the shorthand `.leaf`."""
    for line in table.splitlines():
        first = line.split("|")[1] if line.count("|") > 1 else ""
        section, _, leaf = key.rpartition(".")
        if f"`{key}`" in first or (f"`{section}." in first and f"`.{leaf}`" in first):
            return True
    return False


def test_readme_lists_every_config_key():
    """The issue asks the README to list the keys: every key of the config and of every
    scenario's parameters (what `sphlab keys --scenario S` prints) is in its table."""
    from sphlab.config import SimConfig, describe_keys
    from sphlab.scenarios import get_scenario, scenario_names

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    table = _key_table(readme)
    keys = [k for k, _, _ in describe_keys(SimConfig)]
    for name in scenario_names():
        keys += [k for k, _, _ in describe_keys(get_scenario(name).Params, name)]
    assert len(keys) > 40
    missing = [k for k in keys if not _readme_lists(table, k)]
    assert not missing, f"README key table lacks {missing}"
    # the check itself can fail: a missing key, or a table split by a blank line
    assert not _readme_lists(table, "physics.no_such_key")
    assert not _readme_lists(table.replace("`.cylinder_r`", ""), "tunnel.cylinder_r")
    split = readme.replace("| `walls.beta`", "\n| `walls.beta`")
    assert not all(_readme_lists(_key_table(split), k) for k in keys)


@pytest.mark.parametrize("present", [("run.nc.checkpoint", "run.nc.partial"),
                                     ("run.nc.checkpoint",), ()])
def test_a_refused_config_names_the_side_files_it_leaves(tmp_path, capsys, present):
    """A config refused (exit 2) beside an earlier run's checkpoint says it leaves it (and
    its partial record) as it was; the files are untouched."""
    for name in present:
        (tmp_path / name).write_bytes(b"earlier work " + name.encode())
    assert main(["run", CONFIG, "-o", str(tmp_path / "run.nc"), *TINY, "--resume",
                 "--set", "physics.kappa=-1"]) == 2
    err = capsys.readouterr().err.strip()
    said = " and ".join(str(tmp_path / n) for n in present)
    if len(present) == 2:
        assert err.endswith(f"; {said} are left as they were"), err
    elif present:
        assert err.endswith(f"; {said} is left as it was"), err
    else:
        assert err.endswith("expected a number > 0"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(present)
    for name in present:
        assert (tmp_path / name).read_bytes() == b"earlier work " + name.encode()


def test_a_study_jobs_refusal_names_the_run_limits_key(tmp_path, monkeypatch, capsys):
    """In a study's job (SPHLAB_RUN_LIMITS set by the workflow) a limit's refusal names
    the study's run_limits key as well as sphlab run's flag."""
    monkeypatch.setenv("SPHLAB_RUN_LIMITS", "--max-memory-gb 0.001")
    assert main(["run", CONFIG, "-o", str(tmp_path / "m.nc"), *TINY,
                 "--max-memory-gb", "0.001"]) == 2
    err = capsys.readouterr().err
    assert "raise it with run_limits.max_memory_gb in the study config (--max-memory-gb " \
        "of sphlab run)" in err
    monkeypatch.delenv("SPHLAB_RUN_LIMITS")
    assert main(["run", CONFIG, "-o", str(tmp_path / "m.nc"), *TINY,
                 "--max-memory-gb", "0.001"]) == 2
    assert "(raise it with --max-memory-gb)" in capsys.readouterr().err


def test_snapshot_without_times_shows_the_runs_start_thirds_and_end(tmp_path, capsys):
    """The default times were 0, 0.25, 0.5 and 1 s whatever the run's length: a short run
    was warned of three times, a long one never shown past 1 s."""
    out = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY, "--set", "time.save_every=1"]) == 0
    capsys.readouterr()
    assert main(["snapshot", str(out), "-o", str(tmp_path / "s.png")]) == 0
    err = capsys.readouterr().err
    assert "after the last saved frame" not in err and (tmp_path / "s.png").exists()


def test_movie_writes_an_mp4_and_a_gif_from_a_run_record(tmp_path, capsys):
    import imageio

    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY, "--set", "time.save_every=5"]) == 0
    mp4, gif = tmp_path / "m" / "r.mp4", tmp_path / "g" / "r.gif"
    assert main(["movie", str(run), "-o", str(mp4), "--gif", str(gif), "--fps", "10"]) == 0
    err = capsys.readouterr().err
    with sphlab.open_run(run) as ds:
        n = ds.sizes["time"]
    assert f"frame {n}/{n} (100%)" in err and f"({n} frames at 10 fps)" in err
    reader = imageio.get_reader(mp4)
    assert reader.count_frames() == n and reader.get_meta_data()["fps"] == 10.0
    reader.close()
    assert gif.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["r.gif", "r.mp4",
                                                                          "r.nc"]


@pytest.mark.parametrize("extra, said", [
    (["-o", "{d}/m.avi"], "--output '{d}/m.avi'; expected a file name ending in .mp4"),
    (["-o", "{d}/.mp4"], "expected a file name ending in .mp4"),
    (["-o", "{d}/m.mp4", "--gif", "{d}/m.png"], "--gif '{d}/m.png'; expected a file name "
                                                 "ending in .gif"),
    (["-o", "{d}/m.mp4", "--max-frames", "2001"], "--max-frames: got 2001; expected at most 2000"),
    (["-o", "{d}/m.mp4", "--fps", "500"], "--fps: got 500; expected at most 120"),
    (["-o", "{d}"], "expected a file name ending in .mp4"),
    (["-o", "{d}/m.mp4", "--gif", "{d}/r.nc/x.gif"], "--gif"),
])
def test_movie_refuses_bad_arguments_and_writes_nothing(tmp_path, capsys, extra, said):
    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY]) == 0
    capsys.readouterr()
    args = [a.replace("{d}", str(tmp_path)) for a in extra]
    assert main(["movie", str(run), *args]) == 2
    assert said.replace("{d}", str(tmp_path)) in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["r.nc"]


def _run_and_old_movie(tmp_path):
    """A small run's record, loaded, and an earlier movie and preview beside it."""
    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY, "--set", "time.save_every=5"]) == 0
    mp4, gif = tmp_path / "r.mp4", tmp_path / "r.gif"
    mp4.write_bytes(b"old movie")
    gif.write_bytes(b"old preview")
    with sphlab.open_run(run) as ds:
        return ds.load(), mp4, gif


def test_a_movie_stopped_at_any_point_replaces_nothing(tmp_path):
    """write_movie's check() raises (as the CLI's does at a signal) after a frame or just
    before the renames: the earlier movie and preview are left as they were, and no
    temporary file stays."""
    from sphlab import movie

    ds, mp4, gif = _run_and_old_movie(tmp_path)
    n = len(movie.frame_indices(ds.sizes["time"], 120))
    for stop_at in (1, n, n + 1, n + 2):  # a frame, the last frame, after the MP4, the GIF
        calls = {"k": 0}

        def check(stop_at=stop_at, calls=calls):
            calls["k"] += 1
            if calls["k"] == stop_at:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            movie.write_movie(ds, mp4, gif, check=check)
        assert mp4.read_bytes() == b"old movie" and gif.read_bytes() == b"old preview"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["r.gif", "r.mp4", "r.nc"]
    assert movie.write_movie(ds, mp4, gif, check=lambda: None) == n
    assert mp4.stat().st_size > 1000 and gif.read_bytes()[:3] == b"GIF"


def test_a_movie_beyond_the_memory_is_refused_before_the_record_is_loaded(tmp_path, capsys,
                                                                          monkeypatch):
    from sphlab import limits

    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY, "--set", "time.save_every=5"]) == 0
    capsys.readouterr()
    monkeypatch.setattr(limits, "default_max_memory", lambda: 0.2e9)  # below the 0.3 GB base
    monkeypatch.setattr(sphlab.io, "open_run", lambda *a, **k: pytest.fail("loaded"))
    assert main(["movie", str(run), "-o", str(tmp_path / "m.mp4"), "--max-frames", "200"]) == 2
    err = capsys.readouterr().err
    assert "with --max-frames 200 needs about" in err and "expected at most 0.2 GB" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.nc"]



def test_movie_names_the_flag_and_the_file_that_cannot_be_written(tmp_path, capsys):
    """A --gif that is a directory is refused as --gif (it was named -o/--output); a GIF
    that cannot be written is named as the GIF, not as the MP4."""
    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY, "--set", "time.save_every=5"]) == 0
    (tmp_path / "d.gif").mkdir()
    capsys.readouterr()
    assert main(["movie", str(run), "-o", str(tmp_path / "m.mp4"), "--gif",
                 str(tmp_path / "d.gif")]) == 2
    err = capsys.readouterr().err
    assert "--gif" in err and "-o/--output" not in err
    gif = "/proc/sphlab_test_preview.gif"  # a folder where no file can be made, even by root
    mp4 = tmp_path / "new" / "m.mp4"
    assert main(["movie", str(run), "-o", str(mp4), "--gif", gif]) == 1
    assert f"cannot write {gif!r}" in capsys.readouterr().err
    assert not mp4.parent.exists()  # the MP4 is not kept, nor the folder made for it


def test_a_signal_during_the_movies_renames_lets_both_finish(tmp_path):
    """A signal between the MP4's rename and the GIF's would have left a new movie beside
    an old preview: there it is noted, both are renamed, and the command ends as one whose
    signal came late."""
    from contextlib import contextmanager

    from sphlab import movie
    from sphlab.signals import StopFlag

    ds, mp4, gif = _run_and_old_movie(tmp_path)
    flag = StopFlag(raise_first=True)

    @contextmanager
    def renaming():
        with flag.noting():
            os.kill(os.getpid(), signal.SIGINT)  # handled before the first rename
            yield

    with flag.installed():
        movie.write_movie(ds, mp4, gif, renaming=renaming)
    assert flag() and flag.signum == signal.SIGINT
    assert mp4.read_bytes()[:4] != b"old " and gif.read_bytes()[:3] == b"GIF"


def test_a_record_without_rho_is_refused_by_every_reader(tmp_path, capsys):
    """export wrote .vtu files without rho where info, snapshot and movie refused the same
    record; the README says each export file holds rho."""
    import xarray as xr

    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY]) == 0
    bad = tmp_path / "no_rho.nc"
    with xr.open_dataset(run, decode_times=False) as ds:
        ds.drop_vars("rho").to_netcdf(bad)
    capsys.readouterr()
    for command in (["export", str(bad), "-o", str(tmp_path / "vtk")],
                    ["snapshot", str(bad), "-o", str(tmp_path / "s.png")],
                    ["movie", str(bad), "-o", str(tmp_path / "m.mp4")]):
        assert main(command) != 0, command
        assert "lacks the variables ['rho']" in capsys.readouterr().err, command
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_rho.nc", "r.nc"]


def test_snapshot_and_movie_refuse_times_that_do_not_increase(tmp_path, capsys):
    """Every frame at t = 0: export refused it, snapshot drew one panel with a warning
    per time and movie made a movie of it."""
    import netCDF4

    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY, "--set", "time.save_every=5"]) == 0
    with netCDF4.Dataset(run, "a") as ds:
        ds["time"][:] = 0.0
    capsys.readouterr()
    for command in (["snapshot", str(run), "-o", str(tmp_path / "s.png")],
                    ["movie", str(run), "-o", str(tmp_path / "m.mp4")],
                    ["export", str(run), "-o", str(tmp_path / "vtk")]):
        assert main(command) != 0, command
        assert "at frame 1 after 0.0; expected increasing times" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["r.nc"]


def test_the_export_of_a_partial_record_is_named_by_its_run(tmp_path):
    import shutil as sh

    run = tmp_path / "r.nc"
    assert main(["run", CONFIG, "-o", str(run), *TINY]) == 0
    partial = tmp_path / "r.nc.partial"
    sh.copy(run, partial)
    assert main(["export", str(partial), "-o", str(tmp_path / "vtk")]) == 0
    names = sorted(p.name for p in (tmp_path / "vtk").iterdir())
    assert names[:2] == ["r.pvd", "r_0000.vtu"], names  # not r.nc.pvd, r.nc_0000.vtu


def test_the_history_holds_a_command_that_a_shell_runs_again(tmp_path, monkeypatch):
    """The record's history quotes the command (an output name with a space, a --set of a
    YAML list) and names the working directory its relative paths are relative to:
    split as a shell splits it, it is the command that was run."""
    import re
    import shlex

    import netCDF4

    monkeypatch.chdir(tmp_path)
    argv = ["run", CONFIG, "-o", "my run.nc", *TINY,
            "--set", "fluids=[{name: my water, rho0: 1000.0}]"]
    assert main(argv) == 0
    with netCDF4.Dataset(tmp_path / "my run.nc") as ds:
        history = ds.getncattr("history")
    said = re.fullmatch(r"\S+ created by (.*) \(working directory (.*)\)", history)
    assert said, history
    assert shlex.split(said[1]) == ["sphlab", *argv]
    assert shlex.split(said[2]) == [str(tmp_path)]


def test_info_of_a_record_without_fixed_gives_the_density_range(tmp_path, capsys):
    """'fixed' is not among the variables sphlab info needs: its last-frame range of
    rho/rho0 leaves fixed particles out where the record says which they are."""
    import xarray as xr

    out = tmp_path / "run.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY]) == 0
    with xr.open_dataset(out, decode_times=False) as ds:
        ds.drop_vars("fixed").to_netcdf(tmp_path / "nofixed.nc")
    capsys.readouterr()
    assert main(["info", str(tmp_path / "nofixed.nc")]) == 0
    text = capsys.readouterr().out
    assert "last frame    rho/rho0 in [" in text and "(moving particles)" not in text

"""sphlab.study: points, labels, the kinds registry, DAG-time checks, threads; the one
frame-scatter helper."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from sphlab import study

ROOT = Path(__file__).resolve().parents[1]
DAM = str(ROOT / "config" / "scenarios" / "dam_break.yaml")


def _sweep(set_=None, grid=None, **extra):
    return {"config": DAM, "set": {"particles.n_particles": 100, "time.t_end": 0.01,
                                   **(set_ or {})},
            "grid": grid or {"beta": {"key": "walls.beta", "values": [0.25, 0.75]}},
            **extra}


def test_parse_point_strings_and_typed():
    assert study.parse_point("kappa~100.0/mu~0.1") == {"kappa": "100.0", "mu": "0.1"}
    assert study.parse_point("layout~top_bottom/rho~2000.0", typed=True) == {
        "layout": "top_bottom", "rho": 2000.0}
    assert study.parse_point("angle~-20.0", typed=True) == {"angle": -20.0}
    with pytest.raises(ValueError, match="kappa100"):
        study.parse_point("kappa100/mu~0.1")


def test_points_and_overrides_match_the_grid():
    spec = _sweep(grid={"a": {"key": "physics.kappa", "values": [10.0, 100.0]},
                        "b": {"key": "physics.mu", "values": [0.1, 1.0, 10.0]}})
    pts = study.points(spec)
    assert len(pts) == 6 and pts[0] == "a~10.0/b~0.1" and pts[-1] == "a~100.0/b~10.0"
    sets = study.run_overrides(spec, "a~100.0/b~1.0")
    assert sets[-2:] == ["physics.kappa=100.0", "physics.mu=1.0"]
    assert "particles.n_particles=100" in sets


def test_labels_from_the_grid():
    grid = {"layout": {"key": "dam_break.layout", "values": ["x"], "label": ""},
            "rho": {"key": "fluids.1.rho0", "values": [1.0], "label": "heavy rho0"},
            "shake": {"key": "k", "values": [0.0], "label": "shake A", "unit": "m/s2"}}
    assert study.point_label("layout~top_bottom/rho~2000.0", grid) == \
        "top_bottom, heavy rho0 = 2000.0"
    assert study.point_label("shake~3.0", grid) == "shake A = 3.0 m/s2"
    assert study.point_label("beta~0.75", {}) == "beta = 0.75"


@pytest.mark.parametrize("where", ["set", "grid"])
@pytest.mark.parametrize("key, value, expected", [
    ("walls.betta", 0.5, "one of"),          # misspelt key
    ("walls.beta", "high", "a number"),      # wrong type
    ("walls.beta", 1.5, "<= 1"),             # out of range
])
def test_bad_point_names_sweep_point_key_value_expected(where, key, value, expected):
    if where == "set":
        spec = _sweep(set_={key: value},
                      grid={"kappa": {"key": "physics.kappa", "values": [10.0, 100.0]}})
    else:
        spec = _sweep(grid={"b": {"key": key, "values": [value, 0.75]}})
    with pytest.raises(study.StudyError) as info:
        study.check_study({"ok": _sweep(), "broken": spec})
    err = info.value
    assert err.sweep == "broken" and key in err.key and err.value == value
    msg = str(err)
    assert msg.startswith("sweeps.broken, point ") and key in msg and repr(value) in msg
    assert expected in msg
    if where == "grid":
        assert "grid parameter 'b'" in msg and err.point == f"b~{value}"
    else:
        assert "(set)" in msg and err.point == "kappa~10.0"  # the first point fails


def test_kind_requirements_are_checked():
    with pytest.raises(study.StudyError, match="physics.kappa and physics.mu"):
        study.check_study({"s": _sweep(kind="stability")})
    with pytest.raises(study.StudyError, match="kind.*'nope'|'nope'"):
        study.check_study({"s": _sweep(kind="nope")})
    with pytest.raises(study.StudyError, match="one of \\['circle'\\]"):
        study.check_study({"s": _sweep(kind="circle")})
    three = {n: {"key": k, "values": [1.0]} for n, k in
             (("a", "physics.kappa"), ("b", "physics.mu"), ("c", "walls.beta"))}
    with pytest.raises(study.StudyError, match="at most 2 swept"):
        study.check_study({"s": _sweep(grid=three)})
    with pytest.raises(study.StudyError, match="movie: got 'beta~0.5'"):
        study.check_study({"s": _sweep(movie=["beta~0.5"])})
    with pytest.raises(study.StudyError, match="options.metric"):
        study.check_study({"s": _sweep(options={"metric": "speed"})})
    with pytest.raises(study.StudyError, match="snapshots.point"):
        study.check_study({"s": _sweep(snapshots={"point": "beta~1.0", "times": [0.0]})})


def test_mixing_needs_two_fluids():
    grid = {"layout": {"key": "dam_break.layout", "values": ["top_bottom"]},
            "rho": {"key": "fluids.1.rho0", "values": [1000.0]}}
    with pytest.raises(study.StudyError, match="fluids.1: got '1'; expected an index"):
        study.check_study({"m": _sweep(kind="mixing", grid=grid)})
    two = {"fluids": [{"name": "a", "rho0": 1000.0}, {"name": "b", "rho0": 1000.0}]}
    resolved = study.check_study({"m": _sweep(kind="mixing", grid=grid, set_=two)})
    assert list(resolved["m"]) == ["layout~top_bottom/rho~1000.0"]


def test_resolved_points_and_threads():
    """N of a point is its plan's particle slots: the initial particles (max_particles
    does not count without sources), or the capacity of a scenario with sources."""
    from sphlab.load import load_config
    from sphlab.plan import make_plan

    resolved = study.check_study({"s": _sweep(set_={"particles.max_particles": 4000})})
    plan = make_plan(load_config(DAM, ["particles.n_particles=100", "time.t_end=0.01"]))
    assert {r.n_estimate for r in resolved["s"].values()} == {len(plan.particles)}
    assert abs(len(plan.particles) - 100) < 20
    for scenario, cap, key, value in (("tunnel", None, "tunnel.inflow_speed", 1.0),
                                      ("jet", 5000, "jet.angle", -20.0)):
        spec = {"config": str(ROOT / "config" / "scenarios" / f"{scenario}.yaml"),
                "set": {"time.t_end": 0.01, "particles.max_particles": cap},
                "grid": {"a": {"key": key, "values": [value]}}}
        (r,) = study.check_study({"j": spec})["j"].values()
        plan = make_plan(load_config(spec["config"], study.run_overrides(spec, f"a~{value}")))
        assert r.n_estimate == plan.n_capacity == (cap or int(1.5 * plan.n_initial))
        assert r.n_estimate > plan.n_initial, scenario
    assert study.run_threads(2500, 10000) == 1
    assert study.run_threads(10000, 10000) == 1
    assert study.run_threads(10001, 10000) == 2
    assert study.run_threads(32000, 10000) == 4
    assert study.run_threads(32000, 10000, max_threads=2) == 2


def test_work_and_priority_from_the_plan():
    """particle-steps = N x the plan's steps; more work, higher priority (longest first)."""
    from sphlab.load import load_config
    from sphlab.plan import make_plan

    spec = _sweep(set_={"time.t_end": 0.02})
    resolved = study.check_study({"s": spec})["s"]
    for p, r in resolved.items():
        plan = make_plan(load_config(spec["config"], study.run_overrides(spec, p)))
        assert r.particle_steps == r.n_estimate * plan.n_steps > 0
    small = study.ResolvedPoint("s", "a", "dam_break", 100, 10**6, 3e8, 0.0, 1)
    large = study.ResolvedPoint("s", "b", "dam_break", 32000, 3 * 10**9, 3e8, 0.0, 1)
    assert study.priority_of(large) > study.priority_of(small) == 6.0


def test_job_memory_and_time_from_the_plan():
    """mem_mb: the plan's memory estimate (the one its memory limit checks) in MB, rounded
    up to 100, at least 1000; runtime: 5 minutes plus the particle-steps at the rate."""
    from sphlab.limits import memory_need
    from sphlab.load import load_config
    from sphlab.plan import make_plan, neighbours

    spec = _sweep(set_={"time.t_end": 0.02, "particles.n_particles": 20000})
    for p, r in study.check_study({"s": spec})["s"].items():
        plan = make_plan(load_config(spec["config"], study.run_overrides(spec, p)))
        assert r.memory_bytes == memory_need(plan.n_capacity, plan.grid.n_bins,
                                             neighbours(plan.h, plan.spacing)) > 0
    point = study.ResolvedPoint("s", "a", "dam_break", 10**6, 6 * 10**10, 1.75e9 + 1, 0.0, 1)
    assert study.run_memory_mb(point) == 1800
    small = study.ResolvedPoint("s", "b", "dam_break", 100, 1, 3e8, 0.0, 1)
    assert study.run_memory_mb(small) == 1000
    # 6e10 particle-steps at 1e6 a second: 1000 minutes, plus 5
    assert study.run_minutes(point, 1, 1e6) == 1005
    # Amdahl with a serial third: 2 threads 1.5x, 3 threads 1 / (1/3 + 2/9) = 1.8x
    assert study.run_minutes(point, 2, 1e6) == 5 + 667
    assert study.run_minutes(point, 3, 1e6) == 5 + 556
    assert study.run_minutes(point, 1000, 1e6) == 5 + 334  # never more than 3x
    assert study.run_minutes(point, 1, 1e6, max_minutes=240) == 240
    assert isinstance(study.run_minutes(point, 1, 1e6, max_minutes=240.0), int)
    tiny = study.ResolvedPoint("s", "c", "dam_break", 100, 1, 3e8, 0.0, 1)
    assert study.run_minutes(tiny, 1, 1e6) == 6
    # attempts: the first does 235 minutes of work, each later one 235 more (5 to start)
    assert study.run_attempts(point, 1, 1e6, 240) == math.ceil(1000 / 235) == 5
    assert study.run_attempts(point, 1, 1e6, None) == study.run_attempts(tiny, 1, 1e6, 240) == 1


@pytest.mark.parametrize("scenario, sets, key, value", [
    ("dam_break", {"particles.n_particles": 300, "time.t_end": 0.05, "time.save_every": 5},
     "walls.beta", 0.5),
    ("tunnel", {"time.t_end": 0.01, "time.save_every": 3}, "tunnel.inflow_speed", 1.0),
])
def test_record_size_is_what_a_reader_loads(tmp_path, scenario, sets, key, value):
    """record_bytes of a point is the run record as loaded in memory (every variable and
    coordinate), plus RECORD_BYTES_FIXED: what the analysis and movie jobs size by. A
    scenario with sources records every particle slot of its plan in every frame."""
    import os
    import subprocess
    import sys

    import sphlab
    from sphlab.limits import RECORD_BYTES_FIXED

    config = str(ROOT / "config" / "scenarios" / f"{scenario}.yaml")
    spec = {"config": config, "set": sets, "grid": {"a": {"key": key, "values": [value]}}}
    (r,) = study.check_study({"s": spec})["s"].values()
    out = tmp_path / "r.nc"
    args = [a for kv in study.run_overrides(spec, f"a~{value}") for a in ("--set", kv)]
    subprocess.run([sys.executable, "-m", "sphlab", "run", config, "-o", str(out),
                    "--quiet", *args], check=True, env={**os.environ, "SPHLAB_SERVER": "off"})
    with sphlab.open_run(out) as ds:
        loaded = ds.load()
    assert r.record_bytes - RECORD_BYTES_FIXED == loaded.nbytes
    assert loaded.sizes["particle"] == r.n_estimate
    if scenario == "tunnel":
        assert int(loaded["n_active"][0]) < r.n_estimate  # the slots, not the particles


def test_reader_jobs_memory_and_time():
    """Jobs that load whole records: 300 MB + 2.5x the largest record, at least the
    floor; 5 minutes + the records at 5 MB/s, at least the floor."""
    assert study.reader_memory_mb(1.39e9, 2000) == 3800  # the study's N = 31,752 record
    assert study.reader_memory_mb(1e6, 2000) == 2000
    assert study.reader_minutes(1.57e9, 20) == 20  # 5 + 1.57e9 / 5e6 / 60 = 5 + 6
    assert study.reader_minutes(30e9, 20) == 5 + 100
    assert study.reader_minutes(1e6, 20, 600_000) == 5 + 101  # 6000 s of frames + 0.2 s
    # a movie adds 2 MB and 0.5 s + 10 us a particle per frame, at most max_frames of them
    run = study.ResolvedPoint("s", "m", "dam_break", 31752, 0, 0.0, 1.39e9, 1069)
    assert study.movie_memory_mb(run, 120, 3000) == math.ceil((3e8 + 2.5 * 1.39e9
                                                             + 120 * 2e6) / 1e8) * 100
    assert study.movie_memory_mb(run, 3000, 3000) == math.ceil((3e8 + 2.5 * 1.39e9
                                                              + 1069 * 2e6) / 1e8) * 100
    draw = 120 * (0.5 + 1e-5 * 31752)
    assert study.movie_minutes(run, 120, 15) == max(15, 5 + 5 + math.ceil(draw / 60))
    small = study.ResolvedPoint("s", "n", "dam_break", 100, 0, 0.0, 1e5, 10)
    assert study.movie_memory_mb(small, 120, 3000) == 3000
    assert study.movie_minutes(small, 120, 15) == 15


def test_a_retried_reader_asks_for_more_memory():
    """Attempt k of a reader job (Snakemake's ``attempt``) asks k times the first: a job
    killed for its memory is not retried with the same request."""
    assert study.reader_memory_mb(1.39e9, 2000, 2) == 2 * 3800
    assert study.reader_memory_mb(1e6, 2000, 3) == 3 * 2000
    small = study.ResolvedPoint("s", "n", "dam_break", 100, 0, 0.0, 1e5, 10)
    assert study.movie_memory_mb(small, 120, 3000, 2) == 6000
    for bad in (0, -1, 1.5, True, "2"):
        said = re.escape(f"attempt: got {bad!r}; expected an integer")
        with pytest.raises(ValueError, match=said):
            study.reader_memory_mb(1e6, 2000, bad)
        with pytest.raises(ValueError, match="attempt: got"):
            study.movie_memory_mb(small, 120, 3000, bad)


def test_derived_quantities_fail_at_dag_time():
    """The plan's checks (here the step limit) name the sweep, the point and the key."""
    with pytest.raises(study.StudyError, match=r"sweeps.s, point beta~0.25: time.t_end: "
                       r"got 1000000.0; expected a run of at most 10,000,000 steps"):
        study.check_study({"s": _sweep(set_={"time.t_end": 1e6})})


def test_the_shipped_studies_check_clean():
    shipped = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "config" / "studies").glob("*.yaml"))
    assert {"config/studies/default.yaml", "config/studies/tank_at_rest.yaml"} <= set(shipped)
    for path in (*shipped, "config/quick.yaml"):
        sweeps = yaml.safe_load((ROOT / path).read_text())["sweeps"]
        for spec in sweeps.values():
            spec["config"] = str(ROOT / spec["config"])
        resolved = study.check_study(sweeps)
        assert set(resolved) == set(sweeps)


def test_the_schema_lists_exactly_the_kinds_and_every_kind_has_a_section():
    from sphlab import report

    schema = yaml.safe_load((ROOT / "config" / "schema.yaml").read_text())
    kinds = schema["properties"]["sweeps"]["additionalProperties"]["properties"]["kind"]
    assert kinds["enum"] == list(study.KINDS)
    assert set(report.SECTIONS) == set(study.KINDS)
    for kind in study.KINDS:
        assert (ROOT / "report" / "sections" / f"{kind}.md").exists(), kind


def test_every_figure_of_every_kind_has_a_plotting_function():
    from sphlab import plotting

    for kind in study.KINDS.values():
        for fig in (*kind.figures, study.SNAPSHOTS):
            assert callable(getattr(plotting, fig.draw)), fig.draw


def _frames(n_fluids):
    n = 3 * n_fluids
    fluid = np.repeat(np.arange(n_fluids), 3)
    pos = np.random.default_rng(1).random((n, 2))
    return xr.Dataset(
        {"x": (("particle", "time"), pos[:, :1]), "y": (("particle", "time"), pos[:, 1:]),
         "u": (("particle", "time"), np.ones((n, 1))),
         "v": (("particle", "time"), np.zeros((n, 1))), "fluid": ("particle", fluid)},
        coords={"time": [0.0]})


def test_scatter_frame_more_than_eight_fluids():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphlab import plotting

    fig, ax = plt.subplots()
    plotting.scatter_frame(ax, _frames(10), 0, color_by="fluid", names=[])
    cols = [tuple(c.get_facecolor()[0]) for c in ax.collections]
    assert len(cols) == 10
    assert cols[8] == cols[0] and cols[9] == cols[1]  # the palette repeats
    assert len(set(cols[:8])) == 8
    assert [c.get_label() for c in ax.collections][9] == "fluid 9"
    fig.clf()
    ax = fig.add_subplot()
    sc = plotting.scatter_frame(ax, _frames(2), 0, color_by="speed", vmax=2.0)
    assert np.allclose(sc.get_array(), 1.0) and sc.get_clim() == (0.0, 2.0)
    plt.close(fig)


def test_snapshot_grid_and_movie_draw_ten_fluids(tmp_path):
    """The grid and the movie go through scatter_frame: ten fluids do not fail."""
    from sphlab import movie, plotting

    ds = _frames(10)
    ds = ds.assign_coords(time=[0.0]).assign(
        rho=(("particle", "time"), np.ones((30, 1))))
    ds.attrs.update(domain=np.array([0.0, 1.0, 0.0, 1.0]), scenario="test")
    fig = plotting.snapshot_grid([ds], ["ten"], [0.0])
    plotting.save(fig, [tmp_path / "g.png"])
    assert (tmp_path / "g.png").stat().st_size > 1000
    frames = list(movie._frames(ds, 2, "fluid", title="s p"))
    assert len(frames) == 1 and frames[0].ndim == 3


def test_metric_figure_ok_line_has_only_the_stable_runs():
    """One swept parameter: the 'ok' line joins the stable runs only; an unstable run is
    its own marked series, at its value if finite, else at the axis bottom."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from sphlab import plotting

    grid = {"dt": {"key": "time.dt", "values": [0.1, 0.001, 0.02, 0.05, 0.2]}}
    summary = pd.DataFrame({"dt": [0.1, 0.001, 0.02, 0.05, 0.2],
                            "status": ["unstable", "ok", "unstable", "ok", "unstable"],
                            "energy_ratio_end": [5.6, 1.05, 16.2, 1.1, np.nan]})
    data = study.SweepData("dts", {"grid": grid}, [], [], {"metric": "energy_ratio_end"},
                           summary=summary)
    fig = plotting.fig_metric(data)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    ok = lines["ok"]
    assert np.allclose(ok.get_xdata(), [0.001, 0.05])  # in order of dt, stable runs only
    assert np.allclose(ok.get_ydata(), [1.05, 1.1])
    stopped = lines["unstable (value where it stopped)"]
    assert stopped.get_linestyle() == "None"
    assert np.allclose(stopped.get_xdata(), [0.1, 0.02])
    assert np.allclose(stopped.get_ydata(), [5.6, 16.2])
    no_value = lines["unstable, no finite value (marked at the axis bottom)"]
    assert no_value.get_linestyle() == "None"
    assert np.allclose(no_value.get_xdata(), [0.2])
    assert np.isfinite(no_value.get_ydata()).all()
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["ok", "unstable (value where it stopped)",
                      "unstable, no finite value (marked at the axis bottom)"]
    plt.close(fig)


def test_run_size_is_the_plans_and_loads_no_kernel(tmp_path):
    """run_size (what the workflow calls at DAG time) gives make_plan's n_steps for
    every scenario and neither compiles nor loads a kernel."""
    import subprocess
    import sys

    code = (
        "import glob\n"
        "from sphlab.load import load_config\n"
        "from sphlab.plan import run_size\n"
        "from sphlab import grid, neighbors, kernels\n"
        "n = {f: run_size(load_config(f, ['time.t_end=0.01'])).n_steps "
        "for f in sorted(glob.glob('config/scenarios/*.yaml'))}\n"
        "print(n)\n"
        "loaded = [d for m in (grid, neighbors, kernels) for d in vars(m).values()\n"
        "          if hasattr(d, 'signatures') and d.signatures]\n"
        "assert not loaded, loaded\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    from sphlab.load import load_config
    from sphlab.plan import make_plan

    steps = eval(out.stdout)  # noqa: S307 - our own subprocess's dict of ints
    assert len(steps) >= 6
    for f, n in steps.items():
        assert make_plan(load_config(f, ["time.t_end=0.01"])).n_steps == n > 0


@pytest.mark.parametrize("grid, key, expected", [
    ({"mu": {"key": "physics.mu", "values": [0.1, 0.1, 1.0]}}, "grid.mu.values",
     "distinct values (0.1 and 0.1 are both the point mu~0.1)"),
    ({"mu": {"key": "physics.mu", "values": [100, 100.0]}}, "grid.mu.values",
     "distinct values (100 and 100.0 are both the point mu~100.0)"),
    ({"a": {"key": "physics.mu", "values": [0.1]}, "b": {"key": "physics.mu", "values": [1.0]}},
     "grid.b.key", "a key no other grid parameter sweeps (grid.a sweeps it)"),
    ({"layout": {"key": "dam_break.layout", "values": ["top/bottom"]}}, "grid.layout.values",
     "values without '/' or '~'"),
])
def test_a_grid_that_would_run_a_point_twice_or_split_its_path_is_refused(grid, key, expected):
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": _sweep(grid=grid)})
    assert info.value.key == key and info.value.point is None
    assert str(info.value).startswith(f"sweeps.s: {key}: got ") and expected in str(info.value)


def test_points_that_differ_only_in_the_checkpoint_interval_are_two_points():
    """The check compares whole configs: time.checkpoint_every changes no result (the
    workflow does not rerun for it) but is a value the user swept."""
    grid = {"every": {"key": "time.checkpoint_every", "values": [10.0, 60.0]}}
    assert len(study.check_study({"s": _sweep(grid=grid)})["s"]) == 2


def test_a_value_given_twice_in_two_spellings_is_refused_naming_both_points():
    """'1e2' (quoted: a string) and 100 are two paths, kappa~1e2 and kappa~100, but one
    run: refused at the DAG, not found when the analysis cannot unstack the sweep."""
    grid = {"kappa": {"key": "physics.kappa", "values": ["1e2", 100, 1000.0]}}
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": _sweep(grid=grid)})
    assert info.value.key == "grid" and info.value.point is None
    assert "kappa~1e2" in str(info.value) and "kappa~100" in str(info.value)
    assert "points that make different runs" in str(info.value)


@pytest.mark.parametrize("bad", ["abc", -0.05])
def test_a_bad_grid_value_is_named_as_such_when_the_sweep_has_a_movie(bad):
    """The points are resolved before the movie and snapshot points are looked up: a
    user who mistyped the value of the movie's point (0.1) was told the movie's point is
    missing, not what is wrong with the value."""
    grid = {"mu": {"key": "physics.mu", "values": [0.05, bad, 0.2]}}
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": _sweep(grid=grid, movie=["mu~0.1"],
                                       snapshots={"point": "mu~0.1", "times": [0.0]})})
    assert info.value.key.startswith("physics.mu"), str(info.value)
    assert repr(bad) in str(info.value) and "movie" not in str(info.value)


def test_study_files_are_read_strictly(tmp_path):
    twice = tmp_path / "twice.yaml"
    twice.write_text("sweeps:\n  s1: {grid: {}}\n  s2: {}\n  s1: {config: x}\n")
    with pytest.raises(study.StudyFileError, match=r"twice.yaml, line 4: key 's1' given twice "
                       r"in one mapping \(first on line 2\)"):
        study.read_yaml(str(twice))
    grid = tmp_path / "grid.yaml"
    grid.write_text("grid:\n  mu: {key: physics.mu, values: [1]}\n"
                    "  mu: {key: walls.beta, values: [0.5]}\n")
    with pytest.raises(study.StudyFileError, match="line 3: key 'mu' given twice"):
        study.read_yaml(str(grid))
    bad = tmp_path / "bad.yaml"
    bad.write_text("sweeps: [\n")
    with pytest.raises(study.StudyFileError, match="bad.yaml: not valid YAML"):
        study.read_yaml(str(bad))
    colon = tmp_path / "colon.yaml"
    colon.write_text("sweeps:\n  s1:\n    config:config/scenarios/dam_break.yaml\n"
                     "    grid: {}\n")
    with pytest.raises(study.StudyFileError) as err:
        study.read_yaml(str(colon))
    assert "colon.yaml: not valid YAML" in str(err.value)
    assert f'in "{colon}", line 4' in str(err.value)
    assert ("line 3 'config:config/scenarios/dam_break.yaml' has no space after its colon "
            "(write 'config: config/scenarios/dam_break.yaml')") in str(err.value)
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("sweeps:\n  s1: {grid: {mu: {key: physics.mu, values: [1]}}}\n")
    b.write_text("results: elsewhere\nsweeps:\n  s1: {grid: {beta: {key: walls.beta, "
                 "values: [0.5]}}}\n")
    with pytest.raises(study.StudyFileError, match=r"b.yaml: sweeps.s1: also in .*a.yaml"):
        study.check_config_files([str(a), str(b)])
    assert study.check_config_files([str(a)]) == [yaml.safe_load(a.read_text())]


def test_a_study_file_gives_its_settings_beneath_the_command_line(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("results: from_study\nmovies: {fps: 5}\nsweeps:\n  s: {config: c}\n")
    base = {"results": "results", "movies": {"fps": 20, "max_frames": 120}, "study": "x"}
    merged = study.with_study_file(base, str(path), [], {})
    assert merged["results"] == "from_study" and merged["sweeps"] == {"s": {"config": "c"}}
    assert merged["movies"] == {"fps": 5, "max_frames": 120}
    assert base["results"] == "results"  # the input is not changed
    cli = study.with_study_file({**base, "results": "cli"}, str(path), [{"movies": {"fps": 9}}],
                                {"results": "cli"})
    assert cli["results"] == "cli" and cli["movies"]["fps"] == 9
    with pytest.raises(study.StudyFileError, match=r"study: got '.*nope.yaml'; expected a "
                       "readable study file"):
        study.with_study_file(base, str(tmp_path / "nope.yaml"), [], {})


def test_the_study_summary_says_its_size_and_warns_of_a_full_disk():
    """`snakemake -n` says runs, work, record sizes and the largest run; it warns when the
    records still to write may not fit the free space (not for runs already done)."""
    def point(sweep, name, n, steps, record):
        return study.ResolvedPoint(sweep, name, "dam_break", n, n * steps, 1e9, record, 11)

    resolved = {"a": {"x~1": point("a", "x~1", 1000, 600, 2e8),
                      "x~2": point("a", "x~2", 4000, 600, 9e8)},
                "b": {"y~1": point("b", "y~1", 500, 100, 1e6)}}
    lines = study.study_summary(resolved, 1e6, lambda r: 0.0, 2e9)
    assert len(lines) == 1, lines
    assert lines[0].startswith("sphlab: the study: 3 runs in 2 sweeps, 3.05e+06 "
                               "particle-steps (3 s of one thread at the 1e+06 a second")
    assert "records of up to 1.1 GB (uncompressed)" in lines[0]
    assert lines[0].endswith("the largest: sweeps.a, point x~2 (4,000 particle slots, "
                             "11 frames, up to 0.9 GB)")
    warned = study.study_summary(resolved, 1e6, lambda r: 0.0, 1.0e9)
    assert len(warned) == 2 and "not yet on disk take up to 1.1 GB" in warned[1]
    assert "1 GB are free where they go" in warned[1]
    done = {"x~2": 9e8, "x~1": 1e8}  # x~2's record there, half of x~1's partial record
    lines = study.study_summary(resolved, 1e6, lambda r: done.get(r.point, 0.0), 1.5e8)
    assert len(lines) == 1  # 1e8 + 1e6 more: fits
    lines = study.study_summary(resolved, 1e6, lambda r: done.get(r.point, 0.0), 1.0e8)
    assert len(lines) == 2 and "up to 0.101 GB" in lines[1]
    assert "minutes of one thread" in study.study_summary(resolved, 1e3, lambda r: 1e12, 0)[0]
    assert "days of one thread" in study.study_summary(resolved, 1e1, lambda r: 1e12, 0)[0]
    big = {"a": {"x~1": point("a", "x~1", 10**6, 10**6, 2.5e12)}}
    assert "records of up to 2.5 TB" in study.study_summary(big, 1e6, lambda r: 0.0, 1e15)[0]
    assert study.study_summary({}, 1e6, lambda r: 0.0, 0) == []


def test_numbers_yaml_1_1_leaves_as_strings_become_floats(tmp_path):
    """PyYAML (so Snakemake's --configfile) reads 1e3 and 2.5e-4 as strings; the study
    files are read as YAML 1.2 reads them (a quoted "1e3" stays a string), in every
    setting, so a grid of [100.0, 1e2] is refused as one point twice, [1e2, 5e2] sorts
    as numbers and checkpoint_every: 1e3 is a number."""
    path = tmp_path / "s.yaml"
    path.write_text("checkpoint_every: 1e3\nsweeps:\n  s:\n    grid:\n      k: {key: "
                    "physics.kappa, values: [100.0, 1e2, 1e3, -2.5e-4, .5E+1, '1e3', 1e3x, "
                    "3]}\n    label: 1e3 things\n    unit: '1E3'\n")
    assert yaml.safe_load(path.read_text())["checkpoint_every"] == "1e3"  # the trap
    data = study.read_yaml(str(path))
    assert data["checkpoint_every"] == 1000.0
    got = data["sweeps"]["s"]
    assert got["grid"]["k"]["values"] == [100.0, 100.0, 1000.0, -2.5e-4, 5.0, "1e3", "1e3x", 3]
    assert got["label"] == "1e3 things" and got["unit"] == "1E3"
    with pytest.raises(study.StudyError, match="distinct values"):
        study.check_grid("s", got["grid"])

def _study(**top):
    return {"sweeps": {"s1": {"config": DAM, "grid": {"beta": {"key": "walls.beta",
                                                                "values": [0.5]}}}}, **top}


@pytest.mark.parametrize("change, where, words", [
    (lambda c: c.update(sweep=c.pop("sweeps")), "the study config",
     ["unknown key 'sweep'", "did you mean 'sweeps'?"]),
    (lambda c: c["sweeps"]["s1"].update(confg=c["sweeps"]["s1"].pop("config")), "sweeps.s1",
     ["unknown key 'confg'", "did you mean 'config'?"]),
    (lambda c: c.update({"results:out": None}), "the study config",
     ["unknown key 'results:out'", "write 'results: out' (a space after the colon)"]),
    (lambda c: c.update({"resuls": "out"}), "the study config",
     ["unknown key 'resuls'", "did you mean 'results'?"]),
    (lambda c: c["sweeps"]["s1"].update({"kind:walls": None}), "sweeps.s1",
     ["unknown key 'kind:walls'", "YAML read 'kind:walls' as one key with no value: write "
      "'kind: walls' (a space after the colon)"]),
    (lambda c: c["sweeps"]["s1"]["grid"]["beta"].update(values=[]),
     "sweeps.s1.grid.beta.values", ["got []", "at least 1 item"]),
    (lambda c: c["sweeps"]["s1"]["grid"]["beta"].pop("key"), "sweeps.s1.grid.beta",
     ["'key' is missing"]),
    (lambda c: c["sweeps"]["s1"].update(kind="wals"), "sweeps.s1.kind",
     ["got 'wals'", "one of ['validation'", "(did you mean 'walls'?)"]),
    (lambda c: c.update(movies={"fps": 0}), "movies.fps", ["got 0", ">= 1"]),
    (lambda c: c["sweeps"]["s1"]["grid"]["beta"].update(values=[[1]]),
     "sweeps.s1.grid.beta.values.0", ["got [1]", "number or string"]),
    (lambda c: c["sweeps"]["s1"].update(movie="some"), "sweeps.s1.movie",
     ["got 'some'", '"all", or a list of paths']),
    (lambda c: c["sweeps"]["s1"].update(movie={"a": 1}), "sweeps.s1.movie",
     ["got {'a': 1}", '"all", or a list of paths']),
])
def test_a_study_outside_the_schema_is_refused_in_one_line(change, where, words):
    """Snakemake's own check printed the whole schema (499 lines for a misspelt
    `sweeps`); the study's names the key, the value and what was expected, once."""
    config = _study()
    change(config)
    with pytest.raises(study.StudyFileError) as info:
        study.check_schema(config, str(ROOT / "config" / "schema.yaml"), ["my.yaml"])
    text = str(info.value)
    assert text.startswith(f"{where}: ") and "(from my.yaml)" in text, text
    assert all(w in text for w in words), text
    assert "\n" not in text and len(text) < 400


def test_a_study_within_the_schema_passes_it():
    study.check_schema(_study(movies={"fps": 5}), str(ROOT / "config" / "schema.yaml"), [])


def test_a_study_file_beside_sweeps_in_a_configfile_is_refused():
    """--config study=X with a --configfile that has sweeps: ran the configfile's sweeps
    and ignored X without a word."""
    layers = [{"sweeps": {"s1": {}}}, {"movies": {"fps": 5}}]
    files = ["a.yaml", "b.yaml"]
    with pytest.raises(study.StudyFileError, match=r"study: got 'x.yaml' \(from --config\)"
                       r".*sweeps: of a.yaml"):
        study.check_one_study_source(layers, files, {"study": "x.yaml"})
    with pytest.raises(study.StudyFileError, match=r"\(from b.yaml\)"):
        study.check_one_study_source([layers[0], {"study": "x.yaml"}], files, {})
    study.check_one_study_source(layers, files, {})  # the sweeps alone: the study
    study.check_one_study_source([{"movies": {}}], ["a.yaml"], {"study": "x.yaml"})


def test_kind_options_and_snapshot_times_name_what_the_sweep_ran():
    """Refused at `snakemake -n` (they failed in the figure job, or drew another case
    than the report named): a stability slice off the grid, a mixing ratio the sweep
    does not run or that is not a number, snapshot times after t_end."""
    grid = {"kappa": {"key": "physics.kappa", "values": [100.0, 1000.0]},
            "mu": {"key": "physics.mu", "values": [0.1, 1.0]}}
    with pytest.raises(study.StudyError, match=r"options.kappa_slice_mu: got 0.5; expected "
                       r"one of the grid's physics.mu values \[0.1, 1.0\]"):
        study.check_study({"s": _sweep({"time.dt": 1e-4}, kind="stability", grid=grid,
                                       options={"kappa_slice_mu": 0.5})})
    ok = study.check_study({"s": _sweep({"time.dt": 1e-4}, kind="stability", grid=grid, options={
        "kappa_slice_mu": 1.0, "mu_slice_kappa": None})})
    assert len(ok["s"]) == 4
    mix = {"layout": {"key": "dam_break.layout", "values": ["top_bottom"]},
           "rho": {"key": "fluids.1.rho0", "values": [2000.0]}}
    two = {"fluids": [{"name": "a", "rho0": 1000.0}, {"name": "b", "rho0": 1000.0}]}
    for bad in (7.0, "abc", True):
        with pytest.raises(study.StudyError, match=r"options.interface_ratio: got .*; "
                           r"expected one of the sweep's rest-density ratios .*\[2.0\]"):
            study.check_study({"m": _sweep(kind="mixing", grid=mix, set_=two,
                                           options={"interface_ratio": bad})})
    study.check_study({"m": _sweep(kind="mixing", grid=mix, set_=two,
                                   options={"interface_ratio": 2})})
    study.check_study({"m": _sweep(kind="mixing", grid=mix, set_=two)})  # the default
    with pytest.raises(study.StudyError, match=r"point beta~0.25: snapshots.times: got "
                       r"\[0.0, 5.0\]; expected times within the run, 0 to its t_end = "
                       r"0.01 s \(\[5.0\] come after it\)"):
        study.check_study({"s": _sweep(snapshots={"point": "beta~0.25", "times": [0.0, 5.0]})})


def test_a_results_folder_the_study_cannot_use_is_refused_naming_it(tmp_path):
    """Empty (the outputs would go under /), the root, the workflow's own directory or
    one above it, a file, a path under a file, or a folder that cannot be made: refused,
    and nothing is left behind; a new folder (deep) or an existing one passes."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("x")
    cases = {"": "non-empty path", "   ": "non-empty path", "/": "file system's root",
             ".": "holds the workflow", "..": "holds the workflow",
             "notes.txt": "is not a directory", "notes.txt/runs": "is not a directory",
             "/proc/sphlab-nope": "cannot be written"}
    for results, expected in cases.items():
        with pytest.raises(study.StudyFileError) as err:
            study.check_results_folder(results, str(work))
        assert f"results: got {results!r}" in str(err.value) and expected in str(err.value)
    with pytest.raises(study.StudyFileError, match="got None"):
        study.check_results_folder(None, str(work))
    (work / "gone").symlink_to(tmp_path / "nowhere" / "at_all")
    with pytest.raises(study.StudyFileError, match="is a symbolic link to nothing"):
        study.check_results_folder("gone/results", str(work))
    for fine in ("results", "a/b/c", str(tmp_path / "elsewhere")):
        study.check_results_folder(fine, str(work))
    assert sorted(p.name for p in work.iterdir()) == ["gone", "notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    # an existing folder is not probed (a read-only one stays open to -n and --summary)
    done = work / "done"
    done.mkdir()
    (work / "linked").symlink_to(done)
    for fine in ("done", "linked"):
        study.check_results_folder(fine, str(work))
    assert list(done.iterdir()) == []


@pytest.mark.parametrize("results", ["config", "data", "src", "workflow", "tests",
                                     "profiles", ".snakemake", "src/sphlab/out", "./data/x",
                                     "config/../workflow/r"])
def test_a_results_folder_inside_the_workflows_own_folders_is_refused(tmp_path, results):
    """The study's outputs do not go into the sources, the inputs or a tool's state
    (runs/ and report/ written into data/ or src/)."""
    with pytest.raises(study.StudyFileError) as err:
        study.check_results_folder(results, str(tmp_path))
    assert f"results: got {results!r}" in str(err.value)
    assert "not inside the workflow's folder" in str(err.value)
    assert list(tmp_path.iterdir()) == []
    study.check_results_folder("results_my_study", str(tmp_path))
    study.check_results_folder("my/config", str(tmp_path))  # a folder of that name elsewhere


def test_the_studys_run_limits_bound_its_runs_and_name_their_keys():
    """run_limits.max_steps and .max_output_gb are checked at DAG time, and the refusal
    says which run_limits key raises them (not a sphlab run flag the study cannot pass);
    a raised limit lets the same run through; the flags the runs get say the same."""
    spec = _sweep(set_={"time.t_end": 0.05})
    run = study.check_study({"s": spec})["s"]["beta~0.25"]
    steps = run.particle_steps // run.n_estimate
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec}, {"max_steps": steps - 1, "max_output_gb": None})
    assert info.value.key == "time.t_end"  # dt from the default rule
    assert "raise the limit with run_limits.max_steps in the study config" in str(info.value)
    study.check_study({"s": spec}, {"max_steps": steps})
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec}, {"max_output_gb": 1e-6})
    assert info.value.key == "time.save_every"
    assert "run_limits.max_output_gb in the study config" in str(info.value)
    assert study.run_limit_flags({"max_steps": 500, "max_memory_gb": 2.5,
                                  "max_output_gb": None}) == \
        "--max-steps 500 --max-memory-gb 2.5"
    assert study.run_limit_flags({}) == study.run_limit_flags(None) == ""
    # YAML 1.2 reads 1e6 as a float: the run gets the whole number, and a GB value exactly
    assert study.run_limit_flags({"max_steps": 1e6, "max_output_gb": 12.3456789,
                                  "max_memory_gb": 1e-05}) == \
        "--max-steps 1000000 --max-output-gb 12.3456789 --max-memory-gb 1e-05"
    # a memory limit the study gives is checked at DAG time too, naming its key
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec}, {"max_memory_gb": 0.001})
    assert "run_limits.max_memory_gb in the study config" in str(info.value)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_grid_value_that_is_not_finite_is_refused_as_itself(bad):
    """A NaN grid value was reported as the point 'mu~NA' with the value 'NA'."""
    spec = _sweep(grid={"mu": {"key": "physics.mu", "values": [bad, 0.1]}})
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec})
    assert info.value.key == "grid.mu.values" and info.value.point is None
    assert f"got {bad!r}; expected finite numbers" in str(info.value)


def test_a_run_limit_that_is_not_finite_or_a_looping_results_path_is_refused(tmp_path):
    with pytest.raises(study.StudyFileError, match=r"run_limits.max_memory_gb: got inf; "
                                                   "expected a finite number > 0"):
        study.check_run_limits({"max_memory_gb": float("inf"), "max_steps": None})
    study.check_run_limits({"max_memory_gb": 2.0, "max_steps": None})
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with pytest.raises(study.StudyFileError, match="results: got 'a/results'; expected a "
                                                   "folder a path can reach"):
        study.check_results_folder("a/results", str(tmp_path))



@pytest.mark.parametrize("options, said", [
    ({"metrc": "t_end"}, "(did you mean 'metric'?)"),
    ({"metric:max_compression": None}, "write 'metric: max_compression' (a space after the "
                                       "colon)"),
])
def test_an_unknown_option_is_named_with_a_hint(options, said):
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": _sweep(options=options)})
    assert info.value.key == "options" and said in str(info.value)


@pytest.mark.parametrize("key, units", [
    ("physics.kappa", "m2 s-2"), ("physics.mu", "Pa s"), ("walls.beta", "1"),
    ("fluids.1.rho0", "kg m-3"), ("forcing.shake_amplitude.0", "m s-2"),
    ("jet.angle", "degree"), ("circle.tilt", "degree"), ("tunnel.inflow_speed", "m s-1"),
    ("time.dt", "s"),
    ("dam_break.width", "m"), ("physics.density", None), ("dam_break.layout", None),
    ("fluids.1.name", None), ("physics.no_such_key", None), ("no_such.section", None),
    ("forcing.shake_amplitude.2", None), ("", None)])
def test_a_config_keys_units_are_its_declared_or_documented_ones(key, units):
    assert study.key_units(key) == units


def test_every_key_documented_with_units_has_them():
    """Each key whose help ends in a unit, "(m)" or "(m2 s-2)", resolves to it: the
    parser of the help text and the walk through the config sections agree."""
    from sphlab.config import SimConfig
    from sphlab.scenarios import get_scenario, scenario_names
    from sphlab.spec import describe_keys

    rows = describe_keys(SimConfig) + [r for name in scenario_names()
                                       for r in describe_keys(get_scenario(name).Params, name)]
    checked = 0
    for key, _, text in rows:
        said = re.search(r"\(((?:m|s|kg|Hz|Pa)[0-9-]*(?: (?:m|s|kg)[0-9-]*)*)\)", text)
        if said:
            assert study.key_units(key) == said[1], (key, text)
            checked += 1
    assert checked >= 20


def test_grid_entries_get_their_keys_units_and_keep_their_own():
    sweeps = {"a": {"config": "c.yaml", "grid": {
        "kappa": {"key": "physics.kappa", "values": [1.0]},
        "shake": {"key": "forcing.shake_amplitude.0", "values": [0.0], "unit": "m/s2"},
        "layout": {"key": "dam_break.layout", "values": ["single"]}}}}
    out = study.with_key_units(sweeps)
    grid = out["a"]["grid"]
    assert grid["kappa"]["unit"] == "m2 s-2"
    assert grid["shake"]["unit"] == "m/s2"  # the study's own
    assert "unit" not in grid["layout"]
    assert out["a"]["config"] == "c.yaml"
    assert "unit" not in sweeps["a"]["grid"]["kappa"]  # the study itself is not changed


def test_grid_values_given_as_the_text_of_a_number_are_that_number():
    """A quoted "3000" or '1e3' (text) for a number key is the number the config loader
    reads: one spelling in the run's path (kappa~3000.0, as for 3000.0 or 3e3), so the
    points are named as the figures and the movie list name them."""
    sweeps = {"a": {"config": "c.yaml", "grid": {
        "kappa": {"key": "physics.kappa", "values": ["3000", 2e3, "1e3", " 5E2 "]},
        "n": {"key": "particles.n_particles", "values": ["600", "6e2x", 800, "6.5e2", "650.5",
                                                        "1e30"]},
        "layout": {"key": "dam_break.layout", "values": ["single", "1e3"]},
        "w": {"key": "dam_break.width", "values": ["0.25"]},
        "what": {"key": "no.such_key", "values": ["1e3"]},
        "big": {"key": "physics.mu", "values": ["nan", "inf", "1e999", True, None]}}}}
    grid = study.with_numbers_read(sweeps)["a"]["grid"]
    assert grid["kappa"]["values"] == [3000.0, 2000.0, 1000.0, 500.0]
    assert all(type(v) is float for v in grid["kappa"]["values"])
    assert grid["n"]["values"] == [600, "6e2x", 800, 650, "650.5", "1e30"]  # whole, < 2**53
    assert type(grid["n"]["values"][0]) is int
    assert grid["layout"]["values"] == ["single", "1e3"]  # a text key keeps its text
    assert grid["w"]["values"] == [0.25]  # a scenario's own key
    assert grid["what"]["values"] == ["1e3"]  # no such key: refused later, as written
    assert grid["big"]["values"] == ["nan", "inf", "1e999", True, None]  # refused later
    assert sweeps["a"]["grid"]["kappa"]["values"][0] == "3000"  # the study is not changed
    one = {"grid": {"kappa": grid["kappa"]}}
    assert study.points(one) == ["kappa~3000.0", "kappa~2000.0", "kappa~1000.0",
                                 "kappa~500.0"]


def test_a_number_given_as_text_and_as_a_number_is_one_point_once_read():
    grid = {"kappa": {"key": "physics.kappa", "values": ["3000", 3e3]}}
    sweeps = study.with_numbers_read({"s": _sweep(grid=grid)})
    with pytest.raises(study.StudyError) as info:
        study.check_study(sweeps)
    assert info.value.key == "grid.kappa.values"
    assert "are both the point kappa~3000.0" in str(info.value)


@pytest.mark.parametrize("where", ["movie", "snapshots"])
def test_a_movie_or_snapshot_point_spelt_otherwise_is_refused_with_the_point_it_means(where):
    """kappa~3000 for the point kappa~3000.0 (a grid of floats names it so)."""
    grid = {"kappa": {"key": "physics.kappa", "values": ["3000", 2e3]}}
    extra = ({"movie": ["kappa~3000"]} if where == "movie"
             else {"snapshots": {"point": "kappa~3000", "times": [0.0]}})
    with pytest.raises(study.StudyError) as info:
        study.check_study(study.with_numbers_read({"s": _sweep(grid=grid, **extra)}))
    assert info.value.key == ("movie" if where == "movie" else "snapshots.point")
    assert str(info.value).endswith("(did you mean 'kappa~3000.0'?)")


def test_dimensionless_keys_have_the_units_1():
    """sweep.nc's swept coordinates get a key's units: a ratio or count has "1" (CF)."""
    for key in ("walls.beta", "particles.h_factor", "time.cfl", "particles.n_particles",
                "time.save_every", "stability.max_density_ratio",
                "stability.max_energy_growth", "stability.energy_every", "jet.buffer",
                "tunnel.fixed_spacing"):
        assert study.key_units(key) == "1", key
    assert study.key_units("physics.kappa") == "m2 s-2"
    assert study.key_units("dam_break.layout") is None


KAPPA_MU = {"kappa": {"key": "physics.kappa", "values": [10.0, 1000.0]},
            "mu": {"key": "physics.mu", "values": [0.01]}}
MM_COLUMN = {"domain": {"xmin": 0.0, "xmax": 1.0, "ymin": 0.0, "ymax": 0.4},
             "dam_break.width": 0.1, "dam_break.height": 0.2}


def test_a_stability_sweep_needs_a_fixed_dt():
    """The default dt follows each run's kappa: the map's limits, drawn at one dt, would
    be true of none of the runs (the report said they all used the first run's dt)."""
    with pytest.raises(study.StudyError) as info:
        study.check_study({"km": _sweep(kind="stability", grid=KAPPA_MU)})
    msg = str(info.value)
    assert info.value.key == "time.dt" and "got None" in msg and "a fixed time step" in msg
    assert study.check_study({"km": _sweep({"time.dt": 1e-4}, kind="stability",
                                           grid=KAPPA_MU)})


def _validation(set_, grid):
    spec = _sweep(set_, kind="validation", grid=grid)
    spec["set"].pop("particles.n_particles")  # the grid sweeps N (or the spacing)
    return spec


@pytest.mark.parametrize("grid, said", [
    ({"kappa": {"key": "physics.kappa", "values": [100.0, 1000.0]}}, "particles.n_particles"),
    ({"n": {"key": "particles.n_particles", "values": [100, 200]},
      "k": {"key": "physics.kappa", "values": [100.0]}}, "one swept key"),
])
def test_a_validation_sweep_sweeps_the_resolution_only(grid, said):
    with pytest.raises(study.StudyError) as info:
        study.check_study({"v": _validation(MM_COLUMN, grid)})
    assert info.value.key == "grid" and said in str(info.value)


@pytest.mark.parametrize("change, key", [({"dam_break.height": 0.3}, "dam_break.height"),
                                         ({"dam_break.layout": "top_bottom",
                                           "fluids": [{"name": "a", "rho0": 1000.0},
                                                      {"name": "b", "rho0": 1000.0}]},
                                          "dam_break.layout")])
def test_a_validation_sweep_runs_the_experiments_column(change, key):
    grid = {"n": {"key": "particles.n_particles", "values": [100, 200]}}
    with pytest.raises(study.StudyError) as info:
        study.check_study({"v": _validation({**MM_COLUMN, **change}, grid)})
    assert info.value.key == key, str(info.value)
    assert len(study.check_study({"v": _validation(MM_COLUMN, grid)})["v"]) == 2
    spacing = {"s": {"key": "particles.spacing", "values": [0.01, 0.02]}}
    assert len(study.check_study({"v": _validation(MM_COLUMN, spacing)})["v"]) == 2


def test_a_study_of_too_many_runs_is_refused_before_any_point_is_resolved(monkeypatch):
    """A 1000 x 1000 grid is counted (instant) and refused naming the count and max_runs;
    no point is resolved first (that took 4-7 ms a point: over an hour)."""
    grid = {"kappa": {"key": "physics.kappa", "values": [float(i + 1) for i in range(1000)]},
            "mu": {"key": "physics.mu", "values": [0.001 * (i + 1) for i in range(1000)]}}
    monkeypatch.setattr(study, "resolve_point", lambda *a: pytest.fail("resolved a point"))
    with pytest.raises(study.StudyError) as info:
        study.check_study({"small": _sweep(), "huge": _sweep(grid=grid)})
    msg = str(info.value)
    assert msg.startswith("sweeps.huge: grid: got '1,000,000 runs (1000 x 1000)'"), msg
    assert "at most max_runs = 10,000 runs in the study, which has 1,000,002" in msg
    with pytest.raises(study.StudyError, match="at most max_runs = 3 runs"):
        study.check_study({"small": _sweep(), "also": _sweep()}, max_runs=3)
    monkeypatch.undo()
    assert len(study.check_study({"small": _sweep(), "also": _sweep()}, max_runs=4)) == 2


SURGE = ROOT / "data" / "martin_moyce_1952_surge_table2.csv"
HEIGHT = ROOT / "data" / "martin_moyce_1952_height_table6.csv"


@pytest.mark.parametrize("body, said", [
    (None, "no such file"),
    ("dir", "not a regular file"),
    ("tau,H\n0.5,0.9\n", "no column T or Z"),
    ("T,Z\n0.5,1.1\n", "1 row"),
    ("T,Z\n0.5,1.1\n0.7,abc\n", "column Z holds 'abc'"),
    ("T,Z\n0.5,1.1\n0.7,nan\n", "column Z holds nan"),
    ("T,Z\n0.5,1.1\n1,2,3,4\n", "does not read as CSV"),
    (b"\xff\xfe\x00T,Z", "does not read as CSV"),
])
def test_the_experiments_tables_are_read_at_dag_time(tmp_path, body, said):
    """A table a validation job could not read is named at snakemake -n (the key, the
    file, why, what was expected), not by a pandas traceback after the simulations."""
    path = tmp_path / "surge.csv"
    if body == "dir":
        path.mkdir()
    elif isinstance(body, bytes):
        path.write_bytes(body)
    elif body is not None:
        path.write_text(body)
    with pytest.raises(study.StudyFileError) as info:
        study.check_experiment({"surge": str(path), "height": str(HEIGHT)})
    msg = str(info.value)
    assert msg.startswith(f"experiment.surge: got {str(path)!r} (") and said in msg, msg
    assert msg.endswith("expected a CSV table (# comment lines) with the numeric columns "
                        "T and Z"), msg
    study.check_experiment({"surge": str(SURGE), "height": str(HEIGHT)})  # the shipped ones
    with pytest.raises(study.StudyFileError, match="experiment.height: .*no column tau or H"):
        study.check_experiment({"surge": str(SURGE), "height": str(SURGE)})


def test_a_key_both_set_and_swept_is_refused():
    """The grid's values would win without a word over the sweep's set."""
    spec = _sweep({"physics.kappa": 5.0},
                  grid={"kappa": {"key": "physics.kappa", "values": [10.0, 100.0]}})
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec})
    assert str(info.value).startswith("sweeps.s: set.physics.kappa: got 5.0; expected a key "
                                      "the grid does not sweep (grid.kappa sweeps it")


@pytest.mark.parametrize("empty", ["", "  "])
def test_an_empty_grid_value_is_refused_as_written(empty):
    spec = _sweep(grid={"name": {"key": "fluids.0.name", "values": ["water", empty]}})
    with pytest.raises(study.StudyError) as info:
        study.check_study({"s": spec})
    assert str(info.value).startswith(f"sweeps.s: grid.name.values: got {empty!r}; expected "
                                      "values that are not empty"), str(info.value)


def test_a_study_file_with_a_yaml_merge_key_loads(tmp_path):
    """Anchors and `<<:` merges (common in Snakemake configs) are not keys given twice;
    they could not be read at all before."""
    path = tmp_path / "s.yaml"
    path.write_text("sweeps:\n"
                    "  a: &a {config: c.yaml, set: {time.t_end: 0.1}}\n"
                    "  b:\n    <<: *a\n    set: {time.t_end: 0.2}\n")
    assert study.read_yaml(str(path))["sweeps"] == {
        "a": {"config": "c.yaml", "set": {"time.t_end": 0.1}},
        "b": {"config": "c.yaml", "set": {"time.t_end": 0.2}}}


def test_a_backslash_in_a_grid_value_or_the_results_folder_is_refused_at_dag_time(tmp_path):
    """netCDF refuses a record path holding one: every simulation job had failed."""
    spec = _sweep(grid={"name": {"key": "fluids.0.name", "values": ["my\\water", "b"]}})
    with pytest.raises(study.StudyError, match=r"grid.name.values: .*expected values without"):
        study.check_study({"s": spec})
    with pytest.raises(study.StudyFileError, match=r"results: got 'res\\\\x'; expected a "
                       "path without"):
        study.check_results_folder("res\\x", str(tmp_path))

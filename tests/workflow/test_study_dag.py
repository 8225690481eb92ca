"""A study is data: a user's sweeps replace the default, bad points fail at `snakemake -n`
naming sweep, point, key and value, and the README's own study runs end to end."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr
import yaml

import sphlab
from sphlab import study as S

ROOT = Path(__file__).resolve().parents[2]


def _snakemake():
    exe = shutil.which("snakemake") or str(Path(sys.executable).parent / "snakemake")
    if not os.path.exists(exe):
        pytest.fail("snakemake is not installed (it is in the [workflow] extra)")
    return exe


def _dry_run(configfile, results, *extra):
    files = [str(f) for f in (configfile if isinstance(configfile, list) else [configfile])]
    proc = subprocess.run([_snakemake(), "-n", *extra, "--configfile", *files,
                           "--config", f"results={results}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    return proc.returncode, proc.stdout + proc.stderr


def _job_counts(text):
    """{rule: count} from the 'Job stats' table of a dry run."""
    table = text.split("Job stats:")[1].split("total")[0]
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}


def _readme_study():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Your own study")[1].split("\n## ")[0]
    return yaml.safe_load(section.split("```yaml")[1].split("```")[0])


def _expected_jobs(sweeps):
    """The jobs a study needs, from its own spec: nothing of any other sweep."""
    n_runs = n_movies = 0
    per_sweep = {}  # one job per sweep analyses its runs, one draws its figures
    for name, spec in sweeps.items():
        pts = S.points(spec)
        n_runs += len(pts)
        movie = spec.get("movie", [])
        n_movies += len(pts) if movie == "all" else len(movie)
        per_sweep[f"analyse_{name}"] = 1
        if S.figures_of(spec) or S.kind_of(spec).run_figure:
            per_sweep[f"figures_{name}"] = 1
    return {"simulate": n_runs, "movie": n_movies, **per_sweep,
            "study_summary": 1, "report": 1, "all": 1,
            "warm_numba_cache": 1, **({"report_pdf": 1} if _pdf_engine() else {})}


def _pdf_engine() -> bool:
    """Whether the report's PDF is a target here (pandoc and Typst import)."""
    from sphlab.pdf import PdfEngineUnavailable, check_engines

    try:
        check_engines()
    except PdfEngineUnavailable:
        return False
    return True


@pytest.mark.parametrize("which", ["one_sweep", "readme"])
def test_a_study_runs_only_its_own_jobs(tmp_path, which):
    if which == "one_sweep":  # the default study's beta sweep alone
        default = yaml.safe_load((ROOT / "config/studies/default.yaml").read_text())
        sweeps = {"beta": default["sweeps"]["beta"]}
        doc = {"sweeps": sweeps}
    else:
        doc = _readme_study()
        sweeps = doc["sweeps"]
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    code, text = _dry_run(path, tmp_path / "results")
    assert code == 0, text[-3000:]
    counts = _job_counts(text)
    assert counts == _expected_jobs(sweeps)
    assert "kappa_mu" not in text and "resolution" not in text
    n_runs = sum(len(S.points(spec)) for spec in sweeps.values())
    said = re.search(r"^sphlab: the study: (\d+) runs? in (\d+) sweeps?, .* records of up to "
                     r".* \(uncompressed\); the largest: sweeps\.(\w+), point (\S+) ",
                     text, re.M)
    assert said and int(said.group(1)) == n_runs and int(said.group(2)) == len(sweeps), text
    assert said.group(4) in S.points(sweeps[said.group(3)])


def test_default_study_plans_every_sweep(tmp_path):
    code, text = _dry_run(ROOT / "config/studies/default.yaml", tmp_path / "results",
                          "--cores", "2", "--printshellcmds")
    assert code == 0, text[-3000:]
    sweeps = yaml.safe_load((ROOT / "config/studies/default.yaml").read_text())["sweeps"]
    expected = _expected_jobs(sweeps)
    expected.update(validation=1)
    assert _job_counts(text) == expected
    assert expected["simulate"] == 74
    # the simulations in the order of their work: the N = 32,000 validation run first,
    # and every default run on one thread (threads.particles_per_thread = 40,000)
    prio, threads = _simulations(text)
    run = "sweep=resolution, point=n~{}".format
    assert max(prio, key=prio.get) == run(32000) and len(prio) == 74
    assert prio[run(32000)] > prio[run(8000)] > prio[run(2000)]
    assert set(threads.values()) == {1}
    # 10,000 particles per thread: the N = 32,000 run asks for 4, capped by --cores 2
    (tmp_path / "t.yaml").write_text("threads:\n  particles_per_thread: 10000\n")
    code, text = _dry_run([ROOT / "config/studies/default.yaml", tmp_path / "t.yaml"],
                          tmp_path / "results", "--cores", "2", "--printshellcmds")
    assert code == 0, text[-3000:]
    threads = _simulations(text)[1]
    assert threads[run(32000)] == 2 and threads[run(8000)] == 1


def _simulations(text):
    """{wildcards: priority} and {wildcards: NUMBA_NUM_THREADS} of a dry run's simulations."""
    sims = [block for block in text.split("\nrule ")[1:] if block.startswith("simulate:")]
    key = [re.search(r"wildcards: (.*)", b).group(1) for b in sims]
    prio = {k: float(re.search(r"priority: (\S+)", b).group(1)) for k, b in zip(key, sims)}
    threads = {k: int(re.search(r"NUMBA_NUM_THREADS=(\d+)", b).group(1))
               for k, b in zip(key, sims)}
    return prio, threads


@pytest.mark.parametrize("where", ["set", "grid"])
@pytest.mark.parametrize("key, value, expected", [
    ("physics.kapa", 3.0, "expected one of"),
    ("physics.kappa", "stiff", "expected a number"),
    ("physics.kappa", -5.0, "expected a number > 0"),
])
def test_bad_point_fails_at_dry_run_naming_it(tmp_path, where, key, value, expected):
    spec = {"config": "config/scenarios/dam_break.yaml",
            "set": {"particles.n_particles": 100},
            "grid": {"beta": {"key": "walls.beta", "values": [0.5, 1.0]}}}
    if where == "set":
        spec["set"][key] = value
        point = "beta~0.5"
    else:
        spec["grid"]["k"] = {"key": key, "values": [value, 10.0]}  # first point bad
        point = f"beta~0.5/k~{value}"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"sweeps": {"mine": spec}}))
    results = tmp_path / "results"
    code, text = _dry_run(path, results)
    assert code != 0
    assert f"sweeps.mine, point {point}: {key}" in text, text[-2000:]
    assert repr(value) in text and expected in text
    assert not results.exists()  # nothing ran


def test_readme_study_end_to_end(tmp_path):
    """The README's 'Your own study' config, as printed there, on its tiny runs."""
    study = _readme_study()
    path = tmp_path / "my_study.yaml"
    path.write_text(yaml.safe_dump(study))
    results = tmp_path / "results"
    proc = subprocess.run([_snakemake(), "-j2", "--configfile", str(path), "--config",
                           f"results={results}", "--nolock", "--quiet", "all"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (name, spec), = study["sweeps"].items()
    dims = list(spec["grid"])
    with xr.open_dataset(results / "analysis" / name / "sweep.nc", decode_times=False) as sw:
        assert set(sw["total"].dims) == {*dims, "frame"}
        for d in dims:
            assert sw.sizes[d] == len(spec["grid"][d]["values"])
        assert sw["total"].attrs["units"] == "J m-1"
    fig = results / "figures" / name / "metric.png"
    assert fig.stat().st_size > 5000
    report = (results / "report" / "report.md").read_text()
    assert f"## Sweep `{name}`" in report
    assert f"../figures/{name}/metric.png" in report
    # the command that makes it again is this invocation's (its file and --config value)
    assert (f"To make it again: `snakemake -j2 --configfile {path} --config "
            f"results={results}` with ") in report
    from sphlab.report import _fmt

    for p in S.points(spec):  # the table has every run
        assert "| " + " | ".join(
            _fmt(float(v)) for v in S.parse_point(p).values()) in report
    movies = sorted((results / "movies" / name).rglob("*.mp4"))
    assert len(movies) == len(spec["movie"])
    assert all(m.stat().st_size > 1000 for m in movies)
    assert not (results / "runs" / "kappa_mu").exists()
    # every job appended its one attempt to the .attempts.log beside its own log
    logs = sorted((results / "logs").rglob("*.log"))
    own = [f for f in logs if not f.name.endswith(".attempts.log")]
    assert {f.relative_to(results / "logs").parts[0] for f in own} >= {
        "simulate", "analyse", "figures", "movies", "warm_numba_cache.log"}
    for f in own:
        appended = f.with_name(f.name[: -len(".log")] + ".attempts.log").read_text()
        commands = 2 if f.name == "warm_numba_cache.log" else 1  # compile, then a tiny run
        assert appended.count("\n== ") == 2 * commands - 1, f  # headers and exit lines
        assert appended.rstrip().endswith(("exit 0 (ok)", "exit 3 (unstable, record written)"))
    # a value added to a grid that has run: its runs and the sweep's analysis are
    # planned and made (Snakemake alone planned only the figures, and the table and
    # the report kept the old points while naming the new grid)
    first = sorted(spec["grid"])[0]
    old_values = spec["grid"][first]["values"]
    spec["grid"][first]["values"] = [*old_values, 2 * max(old_values)]
    path.write_text(yaml.safe_dump(study))
    code, out = _dry_run(path, results)
    assert code == 0, out[-3000:]
    jobs = _job_counts(out)
    added = len(S.points(spec)) - len(S.points(_readme_study()["sweeps"][name]))
    assert jobs.get("simulate") == added and jobs.get(f"analyse_{name}") == 1, jobs
    proc = subprocess.run([_snakemake(), "-j2", "--configfile", str(path), "--config",
                           f"results={results}", "--nolock", "--quiet", "all"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with xr.open_dataset(results / "analysis" / name / "sweep.nc", decode_times=False) as sw:
        assert sw.sizes[first] == len(old_values) + 1
    code, out = _dry_run(path, results)
    assert code == 0 and "Nothing to be done" in out, out[-3000:]
    # the checkpoint interval cannot change a record: a new one reruns nothing
    proc = subprocess.run([_snakemake(), "-n", "--configfile", str(path), "--config",
                           f"results={results}", "checkpoint_every=7", "--nolock"],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0 and "Nothing to be done" in proc.stdout + proc.stderr, (
        proc.stdout[-3000:] + proc.stderr[-3000:])
    # a job stopped mid-way leaves its outputs marked incomplete; the workflow's default
    # profile (profiles/default) reruns it instead of stopping with IncompleteFilesException
    from base64 import urlsafe_b64encode

    fig = str(results / "figures" / name / "metric.png")
    mark = ROOT / ".snakemake" / "incomplete" / urlsafe_b64encode(fig.encode()).decode()
    mark.parent.mkdir(parents=True, exist_ok=True)
    mark.write_text("")
    try:
        code, out = _dry_run(path, results)
        assert code == 0 and "IncompleteFilesException" not in out, out[-3000:]
        assert _job_counts(out).get(f"figures_{name}") == 1, out[-3000:]
    finally:
        mark.unlink(missing_ok=True)
    # a run record deleted by hand is made again (and what reads it after it)
    lost = results / "runs" / name / f"{S.points(spec)[0]}.nc"
    lost.unlink()
    code, out = _dry_run(path, results)
    assert code == 0 and _job_counts(out).get("simulate") == 1, out[-3000:]


def test_a_key_given_twice_or_a_sweep_in_two_files_fails_at_dry_run(tmp_path):
    """PyYAML (and so Snakemake) would keep the last of two equal keys, and Snakemake
    would merge a sweep given in two config files: both are refused, naming the file."""
    sweep = ("    config: config/scenarios/dam_break.yaml\n"
             "    set: {particles.n_particles: 100, time.t_end: 0.01}\n"
             "    grid:\n      beta: {key: walls.beta, values: [0.5]}\n")
    twice = tmp_path / "twice.yaml"
    twice.write_text("sweeps:\n  s1:\n" + sweep + "  s1:\n" + sweep)
    results = tmp_path / "results"
    code, text = _dry_run(twice, results)
    assert code != 0 and "twice.yaml, line 7: key 's1' given twice" in text, text[-2000:]
    other = tmp_path / "other.yaml"
    other.write_text("sweeps:\n  s1:\n" + sweep)
    first = tmp_path / "first.yaml"
    first.write_text("sweeps:\n  s1:\n" + sweep)
    code, text = _dry_run([first, other], results)
    assert code != 0 and "other.yaml: sweeps.s1: also in" in text, text[-2000:]
    assert not results.exists()


def test_a_study_file_given_as_study_brings_its_own_settings(tmp_path):
    """`--config study=<file>` reads the file's sweeps and its other settings (here
    results and movies), beneath the command line's."""
    mine = tmp_path / "mine"
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"results": str(mine), "sweeps": {"s1": {
        "config": "config/scenarios/dam_break.yaml",
        "set": {"particles.n_particles": 100, "time.t_end": 0.01},
        "grid": {"beta": {"key": "walls.beta", "values": [0.5, 1.0]}}}}}))
    proc = subprocess.run([_snakemake(), "-n", "--config", f"study={path}", "--nolock"],
                          cwd=ROOT, capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-2000:]
    assert f"{mine}/runs/s1/beta~0.5.nc" in text and _job_counts(text)["simulate"] == 2
    override = tmp_path / "cli"
    proc = subprocess.run([_snakemake(), "-n", "--config", f"study={path}",
                           f"results={override}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and f"{override}/runs/s1/beta~1.0.nc" in proc.stdout


def test_exponent_numbers_are_numbers_at_dry_run(tmp_path):
    """1e2 (a string to YAML 1.1, so to Snakemake) is the number 100: beside 100.0 it is
    one point twice, refused at `snakemake -n`; alone it plans the point kappa~100.0
    (it ran as the point k~1e2 too, and the report failed comparing a string and a
    float)."""
    text = ("sweeps:\n  s1:\n    config: config/scenarios/dam_break.yaml\n"
            "    set: {particles.n_particles: 100, time.t_end: 0.01}\n"
            "    grid:\n      kappa: {key: physics.kappa, values: [VALUES]}\n")
    twice = tmp_path / "twice.yaml"
    twice.write_text(text.replace("VALUES", "100.0, 1e2, 1e3"))
    code, out = _dry_run(twice, tmp_path / "results")
    assert code != 0 and "distinct values" in out and "kappa~100.0" in out, out[-2000:]
    once = tmp_path / "once.yaml"
    once.write_text(text.replace("VALUES", "1e2, 5e2, 1e3"))
    code, out = _dry_run(once, tmp_path / "results", "-p")
    assert code == 0, out[-2000:]
    prio, _ = _simulations(out)
    assert sorted(prio) == ["sweep=s1, point=kappa~100.0", "sweep=s1, point=kappa~1000.0",
                            "sweep=s1, point=kappa~500.0"], out[-2000:]


def _tiny_runs(path, results, config, sweep, name, key, values):
    """A one-parameter study of 100-particle runs of ``config`` written to ``path``, and
    its runs made (only the runs): (the study, the run records' paths)."""
    study = {"sweeps": {sweep: {"config": str(config),
                                "set": {"particles.n_particles": 100, "time.t_end": 0.01},
                                "grid": {name: {"key": key, "values": values}}}}}
    path.write_text(yaml.safe_dump(study))
    runs = [str(results / "runs" / sweep / f"{p}.nc") for p in S.points(study["sweeps"][sweep])]
    proc = subprocess.run([_snakemake(), *runs, "-j2", "--nolock", "--configfile", str(path),
                           "--config", f"results={results}"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return study, runs


def test_spaces_in_paths_and_values_reach_the_run_whole(tmp_path):
    """A results folder, a scenario config and a grid value with spaces: the commands
    quote every path (the shell split them: the warm-up failed on the results folder,
    the simulation on the config, and a value left a stray file named by its first word)."""
    where = tmp_path / "my dir"
    where.mkdir()
    config = where / "dam break.yaml"
    shutil.copy(ROOT / "config" / "scenarios" / "dam_break.yaml", config)
    path, results = where / "my study.yaml", where / "res ults"
    study, runs = _tiny_runs(path, results, config, "sp", "g", "physics.gravity",
                             ["[0, -9.81]", "[0, -5]"])
    for run in runs:
        with xr.open_dataset(run, decode_times=False) as ds:
            assert ds.attrs["status"] == "ok"
    made = {f.name for f in (results / "logs" / "simulate" / "sp").iterdir()}
    assert made == {f"{p}{ext}" for p in S.points(study["sweeps"]["sp"])
                    for ext in (".log", ".attempts.log")}


def test_a_run_reruns_when_its_resolved_config_changes_not_its_file(tmp_path):
    """A comment added to the scenario config reruns nothing (it reran every run of
    every study on that file); a changed value reruns the runs it changes."""
    config = tmp_path / "db.yaml"
    shutil.copy(ROOT / "config" / "scenarios" / "dam_break.yaml", config)
    path, results = tmp_path / "s.yaml", tmp_path / "results"
    _, runs = _tiny_runs(path, results, config, "g", "beta", "walls.beta", [0.25, 0.5])
    config.write_text(config.read_text() + "\n# a comment\n")
    code, out = _dry_run(path, results, *runs)
    assert code == 0 and "Nothing to be done" in out, out[-3000:]
    text = config.read_text()
    assert "kappa: 100.0" in text
    config.write_text(text.replace("kappa: 100.0", "kappa: 150.0"))
    code, out = _dry_run(path, results, *runs)
    assert code == 0 and _job_counts(out).get("simulate") == 2, out[-3000:]


def test_an_empty_results_folder_in_a_study_file_fails_the_dry_run(tmp_path):
    """`results: ""` planned every output under / (written there by a real run)."""
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"results": "", "sweeps": {"mine": {
        "config": "config/scenarios/dam_break.yaml", "set": {"particles.n_particles": 100},
        "grid": {"beta": {"key": "walls.beta", "values": [0.5, 1.0]}}}}}))
    proc = subprocess.run([_snakemake(), "-n", "--configfile", str(path), "--nolock"],
                          cwd=ROOT, capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "bad study: results: got ''; expected a folder for the study's outputs" in text
    assert "/runs/" not in text


def test_the_studys_run_limits_reach_its_runs(tmp_path):
    """run_limits reach sphlab run as its --max-* flags, as the DAG checked them: 1e6
    (a float in YAML 1.2) as a whole number of steps (as 1e+06 the run refused it), a
    GB value to the last digit (the record's history holds the command)."""
    import sphlab

    path = tmp_path / "study.yaml"
    path.write_text("run_limits: {max_steps: 1e6, max_output_gb: 12.3456789}\n"
                    + yaml.safe_dump({"sweeps": {"mine": {
                        "config": "config/scenarios/dam_break.yaml",
                        "set": {"particles.n_particles": 100, "time.t_end": 0.01},
                        "grid": {"beta": {"key": "walls.beta", "values": [0.5]}}}}}))
    results = tmp_path / "results"
    record = results / "runs" / "mine" / "beta~0.5.nc"
    proc = subprocess.run([_snakemake(), "-j1", "--configfile", str(path), "--config",
                           f"results={results}", "--nolock", str(record)], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with sphlab.open_run(record) as ds:
        assert "--max-steps 1000000 --max-output-gb 12.3456789" in ds.attrs["history"]


def test_a_bad_experiment_table_fails_at_dry_run(tmp_path):
    """experiment.height naming a file that is not the table (here a study file) fails
    snakemake -n naming the key, not the validation job after the simulations."""
    spec = {"kind": "validation", "config": "config/scenarios/dam_break.yaml",
            "set": {"domain": {"xmin": 0.0, "xmax": 1.0, "ymin": 0.0, "ymax": 0.4},
                    "dam_break.width": 0.1, "dam_break.height": 0.2, "time.t_end": 0.05},
            "grid": {"n": {"key": "particles.n_particles", "values": [100, 200]}}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"sweeps": {"v": spec},
                                    "experiment": {"height": str(path)}}))
    results = tmp_path / "results"
    code, text = _dry_run(path, results)
    assert code != 0
    assert f"bad study: experiment.height: got {str(path)!r} (" in text, text[-2000:]
    assert "expected a CSV table (# comment lines) with the numeric columns tau and H" in text
    assert not results.exists()

"""The workflow is lint-clean (snakemake --lint) and snakefmt-formatted."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool(name):
    exe = shutil.which(name) or str(Path(sys.executable).parent / name)
    if not Path(exe).exists():
        pytest.fail(f"{name} is not installed (see pyproject extras)")
    return exe


def test_snakemake_lint_reports_nothing():
    proc = subprocess.run([_tool("snakemake"), "--lint"], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_snakefiles_are_snakefmt_formatted():
    files = ["Snakefile", *sorted(str(p) for p in (ROOT / "workflow" / "rules").glob("*.smk"))]
    proc = subprocess.run([_tool("snakefmt"), "--check", *files], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_slurm_profile_dry_run(tmp_path):
    """The same workflow plans through the SLURM executor plugin (no cluster needed);
    into an empty results directory, so the plan holds every job whatever is on disk."""
    proc = subprocess.run([_tool("snakemake"), "--profile", "config/profiles/slurm", "-n",
                           "--configfile", "config/quick.yaml", "--config",
                           f"results={tmp_path / 'results'}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "simulate" in proc.stdout + proc.stderr


def _simulate_resources(out: str) -> dict:
    """{point: (mem_mb, runtime)} of the `rule simulate:` jobs of a dry run's output."""
    return {p: (r["mem_mb"], r["runtime"]) for p, r in _resources_of(out, "simulate").items()}


def _slurm_dry_run(tmp_path, study_text, *extra):
    study = tmp_path / "study.yaml"
    study.write_text(study_text)
    proc = subprocess.run([_tool("snakemake"), "--profile", "config/profiles/slurm", "-n",
                           *extra, "--configfile", str(study), "--config",
                           f"results={tmp_path / 'results'}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    return out


BIG = ("sweeps:\n  big:\n    config: config/scenarios/dam_break.yaml\n"
       "    set: {time.t_end: 0.0001, time.dt: 0.00001, time.save_every: 1}\n"
       "    grid: {n: {key: particles.n_particles, values: [2000, 2000000]}}\n"
       "    movie: all\n"
       "threads: {max: 1}\n")


def _resources_of(out: str, rule: str) -> dict:
    """{point or '': {resource: value}} of the jobs of one rule in a dry run's output."""
    jobs = {}
    for block in out.split(f"rule {rule}:")[1:]:
        block = block.split("\n\n")[0]
        point = re.search(r"point=(\S+)", block)
        resources = re.search(r"resources: (.*)", block).group(1)
        jobs[point.group(1) if point else ""] = {
            k: int(v) for k, v in re.findall(r"(mem_mb|runtime)=(\d+)", resources)}
    return jobs


def test_a_large_run_asks_slurm_for_its_memory_and_time(tmp_path):
    """A simulation job's mem_mb and runtime come from its run's plan: a run of 2M
    particles asks for its memory estimate (not a fixed 2 GB), and job_resources sets the
    rate and caps the minutes."""
    out = _slurm_dry_run(tmp_path, BIG + "job_resources: {particle_steps_per_second: 1000, "
                                         "max_runtime: 400}\n")
    jobs = _simulate_resources(out)
    # 2,000 particles: the floor of 1000 MB; 10 steps x about 2,000 at 1000 a second:
    # 20 s -> 1 minute + 5
    assert jobs["n~2000"] == (1000, 6)
    # 2M particles: 250 MB + 1.5 kB each + the bins, over 3 GB; 2e7 particle-steps at 1000
    # a second is 334 minutes + 5, under the cap of 400
    mem, minutes = jobs["n~2000000"]
    assert 3000 < mem < 4000 and abs(minutes - (5 + 2e7 / 1000 / 60)) < 2
    assert "attempts of at most" not in out


def test_the_jobs_that_load_records_ask_for_them(tmp_path):
    """A sweep's analysis asks for its largest record's memory and all its records'
    time, a movie for its record and frames (sphlab.study.reader_*, movie_*): here two
    runs of 1M and 2M particles, 101 frames, records of about 4.2 and 8.3 GB."""
    from sphlab import study

    out = _slurm_dry_run(tmp_path, BIG.replace("time.t_end: 0.0001", "time.t_end: 0.001")
                         .replace("[2000, 2000000]", "[1000000, 2000000]"))
    resolved = study.check_study({"big": {
        "config": "config/scenarios/dam_break.yaml",
        "set": {"time.t_end": 0.001, "time.dt": 0.00001, "time.save_every": 1},
        "grid": {"n": {"key": "particles.n_particles", "values": [1000000, 2000000]}}}})
    runs = resolved["big"]
    small, large = runs["n~1000000"], runs["n~2000000"]
    assert large.n_frames == 101 and large.record_bytes > 1.9 * small.record_bytes > 7e9
    analysis = _resources_of(out, "analyse_big")[""]
    assert analysis == {"mem_mb": study.reader_memory_mb(large.record_bytes, 2000),
                        "runtime": study.reader_minutes(large.record_bytes
                                                        + small.record_bytes, 20, 202)}
    assert analysis["mem_mb"] > 20000 and analysis["runtime"] > 40  # max, and the sum
    movies = _resources_of(out, "movie")
    for point, run in runs.items():
        assert movies[point] == {"mem_mb": study.movie_memory_mb(run, 120, 3000),
                                 "runtime": study.movie_minutes(run, 120, 15)}
    assert movies["n~2000000"]["mem_mb"] > movies["n~1000000"]["mem_mb"] > 10000


def test_a_run_the_time_cap_splits_is_named_with_the_retries_it_needs(tmp_path):
    """max_runtime 100: the 2M run needs 339 minutes, 4 attempts of 100 (each resuming
    and starting again): named at DAG time with the --retries it needs."""
    out = _slurm_dry_run(tmp_path, BIG + "job_resources: {particle_steps_per_second: 1000, "
                                         "max_runtime: 100}\n")
    assert _simulate_resources(out)["n~2000000"][1] == 100
    assert ("sweeps.big, point n~2000000: needs 4 attempts of at most 100 minutes "
            "(job_resources.max_runtime): run with --retries 3 or more") in out
    assert "point n~2000:" not in out


def test_the_attempts_said_follow_the_threads_snakemake_gives(tmp_path):
    """A 2M-particle run with threads.max 8: one thread in a dry run without --cores (4
    attempts of 100 minutes, as its runtime says), eight with --cores 16 (fewer
    attempts, the same as that job's runtime)."""
    text = BIG.replace("threads: {max: 1}", "threads: {particles_per_thread: 10000, max: 8}")
    text += "job_resources: {particle_steps_per_second: 1000, max_runtime: 100}\n"
    one = _slurm_dry_run(tmp_path, text)
    assert "point n~2000000: needs 4 attempts" in one
    eight = _slurm_dry_run(tmp_path, text, "--cores", "16")
    assert "NUMBA_NUM_THREADS=8" in eight and "point n~2000000: needs 2 attempts" in eight


def test_slurm_profile_partition_and_account_as_the_comments_say(tmp_path):
    """The profile's commented partition and account, uncommented as they stand with a
    user's names, plan (names that are Python built-ins, like Penn State's account
    'open', included: the inner quotes keep them strings)."""
    text = (ROOT / "config" / "profiles" / "slurm" / "config.yaml").read_text()
    lines = [ln for ln in text.splitlines() if ln.strip().startswith("# slurm_")]
    assert [ln.split(":")[0].strip("# ") for ln in lines] == ["slurm_partition",
                                                               "slurm_account"]
    text = text.replace(lines[0], "  slurm_partition: \"'all'\"")
    text = text.replace(lines[1], "  slurm_account: \"'open'\"")
    profile = tmp_path / "profile"
    profile.mkdir()
    (profile / "config.yaml").write_text(text)
    proc = subprocess.run([_tool("snakemake"), "--profile", str(profile), "-n",
                           "--configfile", "config/quick.yaml", "--config",
                           f"results={tmp_path / 'results'}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-2000:]
    assert "slurm_partition=all" in out and "slurm_account=open" in out, out[-2000:]


def test_the_light_jobs_run_in_the_controller_on_a_cluster():
    """study_summary, report and report_pdf (tables and text, seconds of work) are local
    rules: a cluster executor runs them in the controller, not as queued jobs."""
    code = (
        "from pathlib import Path\n"
        "from snakemake.api import SnakemakeApi\n"
        "from snakemake.settings.types import (ConfigSettings, OutputSettings,\n"
        "    ResourceSettings, StorageSettings)\n"
        "with SnakemakeApi(OutputSettings()) as api:\n"
        "    wf = api.workflow(resource_settings=ResourceSettings(),\n"
        "        config_settings=ConfigSettings(configfiles=[Path('config/quick.yaml')]),\n"
        "        storage_settings=StorageSettings(), snakefile=Path('Snakefile'))\n"
        "    print(' '.join(sorted(wf._workflow._localrules)))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["report", "report_pdf", "study_summary"], proc.stdout

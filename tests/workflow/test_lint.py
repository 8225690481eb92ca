"""The workflow is lint-clean (snakemake --lint) and snakefmt-formatted."""

import math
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


def test_a_large_run_asks_slurm_for_its_memory_and_time(tmp_path):
    """A simulation job's mem_mb and runtime come from its run's plan: a run of 1M
    particles asks for its memory estimate (not a fixed 2 GB), and job_resources sets the
    rate and caps the minutes."""
    study = tmp_path / "big.yaml"
    study.write_text(
        "job_resources: {particle_steps_per_second: 1000, max_runtime: 400}\n"
        "threads: {max: 1}\n"
        "sweeps:\n  big:\n    config: config/scenarios/dam_break.yaml\n"
        "    set: {time.t_end: 0.0001, time.dt: 0.00001}\n"
        "    grid: {n: {key: particles.n_particles, values: [2000, 2000000]}}\n")
    proc = subprocess.run([_tool("snakemake"), "--profile", "config/profiles/slurm", "-n",
                           "--configfile", str(study), "--config",
                           f"results={tmp_path / 'results'}", "--nolock"], cwd=ROOT,
                          capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    jobs = {m.group(1): (int(m.group(2)), int(m.group(3))) for m in re.finditer(
        r"point=(n~\d+).*?\n\s+priority.*?\n\s+resources: (?=.*mem_mb=(\d+))(?=.*runtime=(\d+))",
        out)}
    # 2,000 particles: the floor of 1000 MB; 10 steps x 2,000 at 1000 a second: 20 s -> 1 + 5
    assert jobs["n~2000"] == (1000, 6)
    # 2M particles: 250 MB + 1.5 kB each + the bins, over 3 GB; 2e7 particle-steps at 1000
    # a second is 334 minutes + 5, under the cap of 400
    mem, minutes = jobs["n~2000000"]
    assert 3000 < mem < 4000 and minutes == 5 + math.ceil(2e7 / 1000 / 60)

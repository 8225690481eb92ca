"""The workflow is lint-clean (snakemake --lint) and snakefmt-formatted."""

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

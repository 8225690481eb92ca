"""A simulate job stopped by SIGTERM and retried by Snakemake (--retries): the retry
resumes from the checkpoint, and the first attempt's messages survive in the run's
.attempts.log although Snakemake empties the job's own log before the retry."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
POINT = "kappa~100.0"


def _snakemake():
    exe = shutil.which("snakemake") or str(Path(sys.executable).parent / "snakemake")
    if not os.path.exists(exe):
        pytest.fail("snakemake is not installed (it is in the [workflow] extra)")
    return exe


def _sphlab_run_pids(output: Path) -> list[int]:
    """Processes ``python -m sphlab run ... -o output`` (not the shell that started them)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if words[1:4] == ["-m", "sphlab", "run"] and str(output) in words:
            pids.append(int(entry.name))
    return pids


def test_a_stopped_and_retried_run_keeps_every_attempts_messages(tmp_path):
    study = {"sweeps": {"one": {
        "config": "config/scenarios/dam_break.yaml",
        "set": {"particles.n_particles": 300, "time.t_end": 2.0},
        "grid": {"kappa": {"key": "physics.kappa", "values": [100.0]}}}}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    results = tmp_path / "results"
    output = results / "runs" / "one" / f"{POINT}.nc"
    env = {**os.environ, "SPHLAB_SERVER": "off"}
    proc = subprocess.Popen(
        [_snakemake(), "-j1", "--retries", "1", "--configfile", str(path), "--config",
         f"results={results}", "checkpoint_every=0.05", "--nolock", "--quiet", "all", "--",
         str(output)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    checkpoint = output.with_name(output.name + ".checkpoint")
    deadline = time.time() + 300
    while not checkpoint.exists():
        assert time.time() < deadline and proc.poll() is None, "no checkpoint came"
        time.sleep(0.02)
    pids = _sphlab_run_pids(output)
    assert len(pids) == 1, pids
    os.kill(pids[0], signal.SIGTERM)
    text = proc.communicate(timeout=600)[0]
    assert proc.returncode == 0, text[-3000:]
    assert output.exists() and not checkpoint.exists()

    logs = results / "logs" / "simulate" / "one"
    attempts = (logs / f"{POINT}.attempts.log").read_text()
    headers = re.findall(r"^== \S+ started on .*--append-log .*$", attempts, re.M)
    exits = re.findall(r"^== \S+ ended after [\d.]+ s: exit (\d+) \((.*)\)$", attempts, re.M)
    assert len(headers) == 2, attempts
    assert exits == [("143", "terminated (SIGTERM)"), ("0", "ok")], attempts
    first, second = attempts.split(headers[1])
    assert "checkpoint kept in" in first and "sphlab: wrote" not in first
    assert "sphlab: wrote" in second
    # the job's own log holds the last attempt only, as Snakemake left it
    own = (logs / f"{POINT}.log").read_text()
    assert "sphlab: wrote" in own and "checkpoint kept in" not in own, own


def _processes_with(word: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if word.encode() in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
            except OSError:
                pass
    return pids


def test_a_controller_killed_during_the_warm_up_does_not_stall_the_next_invocation(tmp_path):
    """The controller is killed (SIGKILL) while warm_numba_cache runs; the job finishes
    on its own, leaving its output marked incomplete. After `snakemake --unlock`, the next
    invocation schedules and runs the simulations (Snakemake alone would run only the
    warm-up again: snakemake/snakemake#4166)."""
    study = {"sweeps": {"one": {
        "config": "config/scenarios/dam_break.yaml",
        "set": {"particles.n_particles": 200, "time.t_end": 0.05},
        "grid": {"kappa": {"key": "physics.kappa", "values": [100.0, 200.0]}}}}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    results = tmp_path / "results"
    runs = [results / "runs" / "one" / f"kappa~{k}.nc" for k in ("100.0", "200.0")]
    warm = results / ".numba_cache_warm.nc"
    args = ["--configfile", str(path), "--config", f"results={results}", "--", *map(str, runs)]
    env = {**os.environ, "SPHLAB_SERVER": "off"}
    controller = subprocess.Popen([_snakemake(), "-j1", "--quiet", "all", *args], cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 300
    while not _processes_with(f"{results}/.numba_cache_warm.nc"):
        assert time.time() < deadline and controller.poll() is None, "no warm-up job came"
        time.sleep(0.01)
    controller.kill()  # SIGKILL: no clean-up; the warm-up job goes on without it
    controller.wait()
    while not warm.exists():
        assert time.time() < deadline, "the warm-up job did not finish"
        time.sleep(0.05)
    while _processes_with(f"{results}/.numba_cache_warm.nc"):
        time.sleep(0.05)
    assert not any(r.exists() for r in runs)
    subprocess.run([_snakemake(), "--unlock", *args], cwd=ROOT, capture_output=True, env=env,
                   check=True)
    # a controller whose lock names the output (one making it now): the mark stays
    lock = ROOT / ".snakemake" / "locks" / "sphlab-test.output.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    lock.write_text(f"{warm}\n")
    try:
        held = subprocess.run([_snakemake(), "-n", "--nolock", "--rerun-incomplete", *args],
                              cwd=ROOT, capture_output=True, text=True, env=env)
    finally:
        lock.unlink()
    assert held.returncode == 0 and "mark removed" not in held.stderr, held.stderr[-2000:]
    assert not re.search(r"^simulate\s+\d+$", held.stdout, re.M)  # Snakemake's bug, as is
    plan = subprocess.run([_snakemake(), "-n", "--rerun-incomplete", *args], cwd=ROOT,
                          capture_output=True, text=True, env=env)
    assert plan.returncode == 0, plan.stdout[-2000:] + plan.stderr[-2000:]
    assert "mark removed, so the simulations are scheduled" in plan.stderr
    assert re.search(r"^simulate\s+2$", plan.stdout, re.M), plan.stdout
    done = subprocess.run([_snakemake(), "-j1", "--rerun-incomplete", "--quiet", "all", *args],
                          cwd=ROOT, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert all(r.exists() for r in runs)


@pytest.mark.parametrize("fail_first", [True, False])
def test_every_attempt_of_a_script_job_is_appended(tmp_path, fail_first):
    """A rule's script (workflow/scripts/_log.py): the job's log holds the last attempt;
    the .attempts.log beside it every attempt, its traceback and exit line included."""
    log = tmp_path / "logs" / "analyse" / "x.log"
    log.parent.mkdir(parents=True)

    def attempt(fail, mem_mb):
        script = "\n".join([
            "import sys",
            f"sys.path.insert(0, {str(ROOT / 'workflow' / 'scripts')!r})",
            "from types import SimpleNamespace as NS",
            "from _log import redirect",
            f"redirect(NS(log=[{str(log)!r}], rule='analyse_x', "
            f"resources=NS(mem_mb={mem_mb}, runtime=20)))",
            f"print('loading records of attempt at {mem_mb} MB')",
            "raise MemoryError('out of memory')" if fail else "print('done')"])
        return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              timeout=120)

    first = attempt(fail_first, 2000)
    assert first.returncode == (1 if fail_first else 0) and first.stderr == "", first.stderr
    second = attempt(False, 4000)
    assert second.returncode == 0
    text = (tmp_path / "logs" / "analyse" / "x.attempts.log").read_text()
    headers = re.findall(r"^== \S+ started on \S+ \(pid \d+\): rule analyse_x "
                         r"\(mem_mb (\d+), runtime 20\)$", text, re.M)
    assert headers == ["2000", "4000"], text
    exits = re.findall(r"^== \S+ ended after [\d.]+ s: exit (\d+) \((.*)\)$", text, re.M)
    if fail_first:
        assert exits == [("1", "error: MemoryError"), ("0", "ok")], text
        assert "Traceback" in text and "MemoryError: out of memory" in text
    else:
        assert exits == [("0", "ok"), ("0", "ok")], text
    assert "attempt at 2000 MB" in text and "attempt at 4000 MB" in text
    own = log.read_text()
    assert "attempt at 4000 MB" in own and "2000" not in own and "done" in own


@pytest.mark.parametrize("ending, code, line", [
    ("sys.exit(2)", 2, ("2", "sys.exit")),
    ("sys.exit()", 0, ("0", "ok")),
    ("raise KeyboardInterrupt", None, ("130", "interrupted")),
    ("import os, signal; os.kill(os.getpid(), signal.SIGTERM); time.sleep(5)", -15,
     ("143", "terminated (SIGTERM)")),
])
def test_a_script_attempts_exit_line_says_how_it_ended(tmp_path, ending, code, line):
    log = tmp_path / "x.log"
    script = "\n".join([
        "import sys, time",
        f"sys.path.insert(0, {str(ROOT / 'workflow' / 'scripts')!r})",
        "from types import SimpleNamespace as NS",
        "from _log import redirect",
        f"redirect(NS(log=[{str(log)!r}], rule='movie', resources=NS(mem_mb=3000)))",
        "print('drawing')", ending])
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    if code is not None:
        assert proc.returncode == code, proc.stderr
    text = (tmp_path / "x.attempts.log").read_text()
    exits = re.findall(r"^== \S+ ended after [\d.]+ s: exit (\d+) \((.*)\)$", text, re.M)
    assert exits == [line], text
    assert "rule movie (mem_mb 3000)" in text and "drawing" in text

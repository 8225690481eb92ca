"""An own-process ``sphlab run`` ends without the interpreter's teardown, but only as a
normal exit would end: atexit callbacks run, stdout and stderr are flushed, and it
falls back to the normal exit while a file is open for writing or a thread runs."""

import os
import subprocess
import sys

import pytest

BEFORE = """
import atexit, os, sys, threading, time
from sphlab.launch import _exit_without_teardown
atexit.register(lambda: print("atexit ran"))
sys.stdout.write("buffered, no newline")
"""


def run(body: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BEFORE + body], capture_output=True,
                          text=True, timeout=60, **kw)


def test_it_exits_at_once_with_the_code_after_atexit_and_a_flush():
    proc = run("_exit_without_teardown(3)\nprint('after the call')\n")
    assert proc.returncode == 3, proc.stderr
    assert proc.stdout == "buffered, no newlineatexit ran\n"


@pytest.mark.parametrize("hold", [
    "f = open(sys.argv[1], 'w'); f.write('x')",  # a file open for writing (buffered)
    "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)",  # a descriptor, read-write
    "threading.Thread(target=time.sleep, args=(0.2,)).start()",  # not a daemon
])
def test_it_leaves_the_exit_to_python_while_something_is_unfinished(hold, tmp_path):
    body = hold + "\n_exit_without_teardown(3)\nprint(' returned')\nsys.exit(4)\n"
    proc = subprocess.run([sys.executable, "-c", BEFORE + body, str(tmp_path / "f.txt")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 4, proc.stderr
    assert proc.stdout == "buffered, no newline returned\natexit ran\n"
    if "'x'" in hold:
        assert (tmp_path / "f.txt").read_text() == "x"  # flushed by the normal exit


def test_a_file_open_for_reading_does_not_hold_it(tmp_path):
    (tmp_path / "in.txt").write_text("data")
    proc = run(f"f = open({str(tmp_path / 'in.txt')!r})\n_exit_without_teardown(0)\n"
               "print('after the call')\n")
    assert proc.returncode == 0, proc.stderr
    assert "after the call" not in proc.stdout


def test_a_failed_flush_makes_success_120_as_python_does():
    # the reader of stdout is gone before the flush (EPIPE); Python's own exit gives 120
    body = "time.sleep(0.5)\n_exit_without_teardown(0)\n"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # buffered
    with subprocess.Popen([sys.executable, "-c", BEFORE + body], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, env=env) as proc:
        proc.stdout.close()
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 120, err


def test_sphlab_run_ends_this_way_and_keeps_its_record_and_code(tmp_path):
    out = tmp_path / "r.nc"
    proc = subprocess.run([sys.executable, "-m", "sphlab", "run", "-o",
                           str(out), "--quiet", "--set", "particles.n_particles=100",
                           "--set", "time.t_end=0.01"],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "SPHLAB_SERVER": "off"})
    assert proc.returncode == 0, proc.stderr
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "ok"
    bad = subprocess.run([sys.executable, "-m", "sphlab", "run", "-o", str(tmp_path / "b.nc"),
                          "--set", "physics.kappa=-1"], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "SPHLAB_SERVER": "off"})
    assert bad.returncode == 2 and "physics.kappa" in bad.stderr
    assert not (tmp_path / "b.nc").exists()


def test_a_profiled_run_keeps_its_profile(tmp_path):
    """cProfile writes its -o file after the program returns: no fast exit under it."""
    prof = tmp_path / "run.prof"
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "sphlab",
                           "run", "-o", str(tmp_path / "r.nc"), "--quiet", "--set",
                           "particles.n_particles=100", "--set", "time.t_end=0.01"],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "SPHLAB_SERVER": "off"})
    assert proc.returncode == 0, proc.stderr
    import pstats

    assert pstats.Stats(str(prof)).total_calls > 0

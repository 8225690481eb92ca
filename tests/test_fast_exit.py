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


@pytest.mark.parametrize("code", [0, 2])
def test_a_failed_flush_is_reported_and_gives_120_as_python_does(code):
    # the reader of stdout is gone before the flush (EPIPE); Python's own exit gives 120
    body = f"time.sleep(0.5)\n_exit_without_teardown({code})\n"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # buffered
    with subprocess.Popen([sys.executable, "-c", BEFORE + body], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, env=env, text=True) as proc:
        proc.stdout.close()
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 120, err
    assert "Exception ignored in: <_io.TextIOWrapper name='<stdout>'" in err
    assert "BrokenPipeError" in err


def test_a_closed_stdout_is_skipped_as_python_does():
    proc = run("sys.stdout.close()\n_exit_without_teardown(0)\n")
    assert proc.returncode == 0, proc.stderr


def test_output_of_the_c_library_is_flushed(tmp_path):
    """printf's buffer (a file: fully buffered) is flushed before the exit."""
    out = tmp_path / "out.txt"
    body = ("import ctypes\nctypes.CDLL(None).printf(b'from C\\n')\n"
            "_exit_without_teardown(0)\n")
    with open(out, "w") as f:
        proc = subprocess.run([sys.executable, "-c", BEFORE + body], stdout=f,
                              stderr=subprocess.PIPE, text=True, timeout=60,
                              env={k: v for k, v in os.environ.items()
                                   if k != "PYTHONUNBUFFERED"})
    assert proc.returncode == 0, proc.stderr
    assert "from C" in out.read_text()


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


SMALL_RUN = ["run", "--quiet", "--set", "particles.n_particles=100", "--set", "time.t_end=0.01"]


@pytest.mark.parametrize(("args", "said", "expect"), [
    (["-i"], 'print("the prompt came")\n', "the prompt came"),  # the prompt after the run
    (["-m", "pdb"], "c\nq\n", "The program exited via sys.exit()"),  # pdb: after the program
])
def test_a_run_under_the_prompt_or_a_debugger_returns_to_it(args, said, expect, tmp_path):
    proc = subprocess.run([sys.executable, *args, "-m", "sphlab", *SMALL_RUN, "-o",
                           str(tmp_path / "r.nc")], input=said, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "SPHLAB_SERVER": "off"})
    assert expect in proc.stdout, proc.stdout + proc.stderr
    assert (tmp_path / "r.nc").exists()


def test_only_the_program_itself_ends_this_way():
    """command() called from a function (a runner of its own) leaves the exit to Python."""
    from sphlab import launch

    def top():
        return launch._is_the_program(sys._getframe(0))

    assert not top()
    assert not launch._is_the_program(sys._getframe(0))  # pytest's frames are above

"""A batch system's stop delivered twice (SLURM signals every process of a job step, and
the Snakemake running the job passes the SIGTERM on) is one stop: the run ends with its
last checkpoint. Once a run has saved a checkpoint, an at-once stop keeps it when the
first signal would have (SIGTERM, SIGHUP), and names it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
ENV = {**os.environ, "SPHLAB_SERVER": "off"}


RUN = [sys.executable, "-m", "sphlab", "run", CONFIG, "--threads", "1", "--quiet",
       "--set", "particles.n_particles=300", "--set", "time.t_end=1.5", "--set",
       "time.checkpoint_every=0.02", "--resume", "-o"]


def _start(out: Path) -> subprocess.Popen:
    """A run that checkpoints every 20 ms, once its first checkpoint is on disk."""
    proc = subprocess.Popen([*RUN, str(out)], stderr=subprocess.PIPE, text=True, env=ENV)
    ckpt = out.with_name(out.name + ".checkpoint")
    deadline = time.time() + 120
    while not ckpt.exists():
        assert time.time() < deadline and proc.poll() is None, "no checkpoint came"
        time.sleep(0.02)
    return proc


def _signal(proc, *signals):
    for i, sig in enumerate(signals):
        if i:
            time.sleep(0.005)
        proc.send_signal(sig)
    return proc.communicate(timeout=120)[1]


@pytest.mark.parametrize("second", [signal.SIGTERM, signal.SIGHUP])
def test_a_repeated_batch_stop_is_one_stop(tmp_path, second):
    out = tmp_path / "run.nc"
    err = _signal(_start(out), signal.SIGTERM, second)
    assert "checkpoint kept in" in err and "twice" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.nc.checkpoint", "run.nc.partial"]
    done = subprocess.run([*RUN, str(out)], capture_output=True, text=True, env=ENV)
    assert done.returncode == 0, done.stderr  # the retry resumes and finishes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.nc"]


def test_sigterm_then_ctrl_c_stops_at_once_and_keeps_the_checkpoint(tmp_path):
    out = tmp_path / "run.nc"
    proc = _start(out)
    err = _signal(proc, signal.SIGTERM, signal.SIGINT)
    assert proc.returncode == 143, err
    # the Ctrl-C stops at once, or comes after the stop was done: the checkpoint stays
    # either way, and is named
    assert "run.nc.checkpoint" in err and (tmp_path / "run.nc.checkpoint").exists(), err


def test_ctrl_c_twice_leaves_nothing(tmp_path):
    """Ctrl-C in a run started afresh leaves nothing, once or twice."""
    out = tmp_path / "run.nc"
    proc = _start(out)
    err = _signal(proc, signal.SIGINT, signal.SIGINT)
    assert proc.returncode == 130, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("first, kept", [(signal.SIGTERM, True), (signal.SIGHUP, True),
                                         (signal.SIGINT, False)])
def test_an_at_once_stop_keeps_what_the_first_signal_keeps(tmp_path, first, kept):
    """The flag's own rule: a checkpoint registered to be kept after SIGTERM or SIGHUP
    survives an at-once stop after those, and is removed after a Ctrl-C."""
    ckpt, other = tmp_path / "run.nc.checkpoint", tmp_path / "tmp.nc"
    for f in (ckpt, other):
        f.write_text("x")
    code = f"""
import os, signal, time
from sphlab.signals import StopFlag
flag = StopFlag()
with flag.installed():
    flag.remove_on_abort({str(other)!r}, {str(ckpt)!r})
    flag.keep_on_abort({str(ckpt)!r}, signals=(signal.SIGTERM, signal.SIGHUP))
    os.kill(os.getpid(), {int(first)})
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=ENV, timeout=60)
    assert proc.returncode == 128 + first, proc.stderr
    assert not other.exists() and ckpt.exists() == kept
    assert ("run.nc.checkpoint kept for --resume" in proc.stderr) == kept, proc.stderr


def test_a_batch_stop_repeated_later_stops_at_once(monkeypatch):
    """Within BATCH_REPEAT_SECONDS a second SIGTERM is the same stop; later (a user's
    second `kill` on a run stuck compiling) it stops at once, as a Ctrl-C does."""
    from sphlab import signals

    now = [100.0]
    monkeypatch.setattr(signals.time, "monotonic", lambda: now[0])
    for later, at_once in ((0.01, False), (signals.BATCH_REPEAT_SECONDS + 0.5, True)):
        flag = signals.StopFlag()
        stopped = []
        monkeypatch.setattr(flag, "_stop_now", lambda: stopped.append(True))
        now[0] = 100.0
        flag._handle(signal.SIGTERM, None)
        now[0] = 100.0 + later
        flag._handle(signal.SIGTERM, None)
        assert flag.signum == signal.SIGTERM and bool(stopped) == at_once, later
    flag = signals.StopFlag()
    stopped = []
    monkeypatch.setattr(flag, "_stop_now", lambda: stopped.append(True))
    flag._handle(signal.SIGTERM, None)
    flag._handle(signal.SIGINT, None)  # a Ctrl-C always stops at once
    assert stopped == [True]

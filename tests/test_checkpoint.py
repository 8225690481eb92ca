"""Checkpoints: a run stopped at any step and resumed gives the uninterrupted record, frame
for frame and bit for bit; a finished run extended equals a longer run; corrupt or foreign
checkpoints are refused."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest
from support import StopAt

import sphlab
from sphlab.checkpoint import CheckpointError, CheckpointInTheWay, sibling
from sphlab.runner import Stopped, extend, simulate

ROOT = Path(__file__).resolve().parents[1]
FRAME_VARS = ("time", "step", "g_x", "g_y", "n_active", "mass_in", "mass_out", "active", "x",
              "y", "u", "v", "rho")
CASES = {
    "dam_break": ("dam_break.yaml", ["particles.n_particles=300", "time.t_end=0.15",
                                     "time.save_every=4"]),
    "tunnel": ("tunnel.yaml", ["particles.n_particles=400", "particles.max_particles=700",
                               "time.t_end=0.15", "time.save_every=4"]),
    "fountain": ("jet.yaml", ["particles.n_particles=200", "particles.max_particles=640",
                              "jet.rate=150", "jet.angle=80", "jet.buffer=2",
                              "time.t_end=0.15", "time.save_every=4"]),
    "two_fluids": ("dam_break.yaml", [
        "particles.n_particles=300", "fluids=[{name: light, rho0: 1000}, {name: heavy, rho0: "
        "2000}]", "dam_break.layout=top_bottom", "time.t_end=0.15", "time.save_every=4"]),
}


def _cfg(case, extra=()):
    name, sets = CASES[case]
    return sphlab.load_config(str(ROOT / "config" / "scenarios" / name), [*sets, *extra])


def _frames(path):
    """The frame variables of a record (with ``serial`` where the run has sources)."""
    with netCDF4.Dataset(path) as ds:
        names = [*FRAME_VARS, *(["serial"] if "serial" in ds.variables else [])]
        return {v: np.array(ds[v][:]) for v in names}, dict(ds.__dict__)


def _assert_same_frames(a, b):
    fa, _ = _frames(a)
    fb, _ = _frames(b)
    assert fa.keys() == fb.keys()
    for v in fa:
        assert fa[v].shape == fb[v].shape, v
        assert np.array_equal(fa[v], fb[v], equal_nan=True), v


@pytest.mark.parametrize("case", sorted(CASES))
def test_stopped_and_resumed_equals_uninterrupted(case, tmp_path):
    full = tmp_path / "full.nc"
    simulate(_cfg(case), full)
    n_steps = int(_frames(full)[1]["n_steps"])
    rng = np.random.default_rng(abs(hash(case)) % 2**32)
    out = tmp_path / "run.nc"
    cfg = _cfg(case, ["time.checkpoint_every=1e-9"])  # a checkpoint at every step, too
    stops = sorted(rng.choice(np.arange(1, n_steps), size=2, replace=False))
    resume = False
    for k in stops:  # stopped twice, at random steps, then run to the end
        with pytest.raises(Stopped) as info:
            simulate(cfg, out, stop=StopAt(int(k) - (stops[0] if resume else 0)),
                     resume=resume)
        assert info.value.checkpoint == sibling(out, ".checkpoint")
        assert not out.exists() and sibling(out, ".partial").exists()
        resume = True
    result = simulate(cfg, out, resume=True)
    assert result.status == "ok"
    assert not sibling(out, ".checkpoint").exists() and not sibling(out, ".partial").exists()
    _assert_same_frames(full, out)
    assert "resumed at step" in _frames(out)[1]["history"]


def test_sigint_or_no_checkpointing_leaves_nothing(tmp_path):
    out = tmp_path / "run.nc"
    with pytest.raises(Stopped) as info:  # SIGINT: the user aborts, nothing is kept
        simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), out,
                 stop=StopAt(5, signal.SIGINT))
    assert info.value.checkpoint is None
    with pytest.raises(Stopped):  # SIGTERM without time.checkpoint_every
        simulate(_cfg("dam_break"), out, stop=StopAt(5))
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_says_it_removed_the_runs_checkpoint(tmp_path):
    """A Ctrl-C after a checkpoint was saved aborts the run and removes the checkpoint;
    the Stopped it raises names the step of the checkpoint removed (the CLI says so)."""
    out = tmp_path / "run.nc"
    with pytest.raises(Stopped) as info:
        simulate(_cfg("dam_break", ["time.checkpoint_every=1e-9"]), out,
                 stop=StopAt(5, signal.SIGINT))
    assert info.value.checkpoint is None and info.value.discarded in (4, 5)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(Stopped) as info:  # none saved: none removed
        simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), out,
                 stop=StopAt(5, signal.SIGINT))
    assert info.value.discarded is None


def test_resume_without_checkpoint_starts_afresh(tmp_path):
    out, full = tmp_path / "run.nc", tmp_path / "full.nc"
    simulate(_cfg("dam_break"), full)
    simulate(_cfg("dam_break"), out, resume=True)
    _assert_same_frames(full, out)


def _stopped(tmp_path, extra=()):
    out = tmp_path / "run.nc"
    with pytest.raises(Stopped):
        simulate(_cfg("dam_break", ["time.checkpoint_every=60", *extra]), out, stop=StopAt(7))
    return out


def test_foreign_checkpoint_refused(tmp_path):
    out = _stopped(tmp_path)
    with pytest.raises(CheckpointError, match="another config"):
        simulate(_cfg("dam_break", ["time.checkpoint_every=60", "physics.kappa=150"]), out,
                 resume=True)
    # the checkpoint interval itself may change
    simulate(_cfg("dam_break", ["time.checkpoint_every=5"]), out, resume=True)
    assert out.exists()


@pytest.mark.parametrize("other", ["another_config", "a_finished_record"])
def test_a_partial_record_of_another_run_is_refused_and_left(tmp_path, other):
    """The partial record beside a checkpoint must be that run's: another config's partial
    (or finished record) copied in had been continued into a record whose first frames
    came from the other run, status ok."""
    import shutil

    out = _stopped(tmp_path)
    partial, ckpt = sibling(out, ".partial"), sibling(out, ".checkpoint")
    if other == "another_config":
        elsewhere = tmp_path / "other"
        elsewhere.mkdir()
        donor = sibling(_stopped(elsewhere, ["physics.kappa=150"]), ".partial")
        said = "made for another config: physics.kappa differ"
    else:
        donor = tmp_path / "finished.nc"
        simulate(_cfg("dam_break", ["time.checkpoint_every=60", "walls.beta=0.5"]), donor)
        said = "made for another config: walls.beta differ"
    shutil.copyfile(donor, partial)
    before = partial.read_bytes(), ckpt.read_bytes()
    with pytest.raises(CheckpointError) as err:
        simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), out, resume=True)
    assert str(err.value).startswith(f"{partial}: not the partial record of checkpoint {ckpt}")
    assert said in str(err.value), str(err.value)
    assert (partial.read_bytes(), ckpt.read_bytes()) == before and not out.exists()


def test_a_run_whose_record_failed_to_close_resumes(tmp_path, monkeypatch):
    """A full disk at the record's close (its status already set): the checkpoint and the
    partial record are kept, and --resume finishes the run as an uninterrupted one."""
    import errno

    from sphlab.io import RunWriter
    from sphlab.runner import Failed

    full, out = tmp_path / "full.nc", tmp_path / "run.nc"
    simulate(_cfg("dam_break"), full)
    real = RunWriter.close

    def close_on_a_full_disk(self):
        self.ds.close()
        self.ds = None
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path))

    monkeypatch.setattr(RunWriter, "close", close_on_a_full_disk)
    with pytest.raises(Failed):
        simulate(_cfg("dam_break", ["time.checkpoint_every=0.001"]), out)
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    monkeypatch.setattr(RunWriter, "close", real)
    simulate(_cfg("dam_break", ["time.checkpoint_every=0.001"]), out, resume=True)
    _assert_same_frames(full, out)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "no_partial"])
def test_corrupt_checkpoint_refused(tmp_path, damage):
    out = _stopped(tmp_path)
    ckpt = sibling(out, ".checkpoint")
    if damage == "garbage":
        ckpt.write_bytes(b"not a checkpoint at all")
    elif damage == "truncated":
        ckpt.write_bytes(ckpt.read_bytes()[:200])
    else:
        sibling(out, ".partial").unlink()
    with pytest.raises(CheckpointError) as err:
        simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), out, resume=True)
    assert not out.exists()
    # numpy's advice to load a file that is no archive as pickled data is not passed on
    assert "pickle" not in str(err.value)
    if damage == "garbage":
        assert "not a readable sphlab checkpoint (not a NumPy .npz archive)" in str(err.value)


def test_cli_resume_refuses_a_corrupt_checkpoint(tmp_path):
    out = _stopped(tmp_path)
    sibling(out, ".checkpoint").write_bytes(b"\x00" * 64)
    name, sets = CASES["dam_break"]
    proc = subprocess.run([sys.executable, "-m", "sphlab", "run",
                           str(ROOT / "config" / "scenarios" / name), "-o", str(out),
                           "--resume", "--quiet", *sum((["--set", s] for s in sets), []),
                           "--set", "time.checkpoint_every=60"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "cannot resume" in proc.stderr and "checkpoint" in proc.stderr
    assert "Traceback" not in proc.stderr


def _cli_run(out, extra=(), *flags):
    name, sets = CASES["dam_break"]
    return subprocess.run([sys.executable, "-m", "sphlab", "run",
                           str(ROOT / "config" / "scenarios" / name), "-o", str(out),
                           "--quiet", *sum((["--set", s] for s in [*sets, *extra]), []),
                           "--set", "time.checkpoint_every=60", *flags],
                          capture_output=True, text=True, timeout=120)


def test_a_run_without_resume_refuses_to_overwrite_a_checkpoint(tmp_path):
    """Forgetting --resume (or resume=True) deleted an unfinished run's checkpoint and
    partial record and started afresh; now it is refused, both files are left as they
    were, and --resume then goes on from them to the uninterrupted run's record."""
    out = _stopped(tmp_path)
    files = {f: f.read_bytes() for f in (sibling(out, ".checkpoint"), sibling(out, ".partial"))}
    with pytest.raises(CheckpointInTheWay, match="expected --resume"):
        simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), out)
    proc = _cli_run(out)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{str(sibling(out, '.checkpoint'))!r} holds the checkpoint of an unfinished " \
        f"run of {str(out)!r} (with its partial record" in proc.stderr
    assert "expected --resume" in proc.stderr and "remove it to start afresh" in proc.stderr
    assert {f: f.read_bytes() for f in files} == files and not out.exists()
    assert _cli_run(out, (), "--resume").returncode == 0
    full = tmp_path / "full.nc"
    simulate(_cfg("dam_break", ["time.checkpoint_every=60"]), full)
    _assert_same_frames(full, out)
    assert not any(f.exists() for f in files)


def test_restart_stale_removes_another_configs_checkpoint_and_starts_afresh(tmp_path):
    """--resume --restart-stale (what the workflow passes): a checkpoint made for another
    config is removed with its partial record, said so, and the run starts afresh: its
    record is the uninterrupted run's, bit for bit."""
    out = _stopped(tmp_path)
    proc = _cli_run(out, ["physics.kappa=150"], "--resume", "--restart-stale")
    assert proc.returncode == 0, proc.stderr
    assert "not resumed" in proc.stderr and "run starts afresh" in proc.stderr
    assert str(sibling(out, ".checkpoint")) in proc.stderr
    assert not sibling(out, ".checkpoint").exists() and not sibling(out, ".partial").exists()
    fresh = tmp_path / "fresh.nc"
    simulate(_cfg("dam_break", ["physics.kappa=150", "time.checkpoint_every=60"]), fresh)
    _assert_same_frames(fresh, out)


@pytest.mark.parametrize("damage", ["garbage", "no_partial"])
def test_restart_stale_keeps_a_checkpoint_it_cannot_read(tmp_path, damage):
    """An unreadable checkpoint, or one whose partial record is gone, may be this run's
    (an I/O error, a file in use): refused as without the flag, nothing removed."""
    out = _stopped(tmp_path)
    if damage == "garbage":
        sibling(out, ".checkpoint").write_bytes(b"\x00" * 64)
    else:
        sibling(out, ".partial").unlink()
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = _cli_run(out, [], "--resume", "--restart-stale")
    assert proc.returncode == 2 and "cannot resume" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_restart_stale_removes_nothing_a_process_holds_locked(tmp_path):
    """A partial record locked by its writer (HDF5 locks the file it writes) is another
    run still going: another config's run is refused, its files left alone."""
    import fcntl

    out = _stopped(tmp_path)
    fd = os.open(sibling(out, ".partial"), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        proc = _cli_run(out, ["physics.kappa=150"], "--resume", "--restart-stale")
    finally:
        os.close(fd)
    assert proc.returncode == 2 and "locked by a process writing it" in proc.stderr, proc.stderr
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()


def test_resume_of_a_partial_record_still_locked_says_so(tmp_path):
    """A run's partial record still locked by its writer (a run stopped by SIGTERM still
    saving its last checkpoint, a second invocation): --resume is refused saying so and
    to resume once it has ended, not that the record cannot be read; nothing removed."""
    import fcntl

    out = _stopped(tmp_path)
    fd = os.open(sibling(out, ".partial"), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        for extra in ([], ["--restart-stale"]):
            proc = _cli_run(out, [], "--resume", *extra)
            assert proc.returncode == 2, proc.stderr
            assert "locked by a process writing it" in proc.stderr, proc.stderr
            assert "resume when it has ended" in proc.stderr, proc.stderr
            assert "cannot be read" not in proc.stderr, proc.stderr
    finally:
        os.close(fd)
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    assert _cli_run(out, [], "--resume").returncode == 0  # unlocked: it resumes


def test_restart_stale_leaves_a_running_jobs_files_alone(tmp_path):
    """The review's race: a run writing its partial record and checkpoints, and a second
    invocation on the same output with another config. The second is refused; the
    first, stopped by SIGTERM afterwards, keeps its checkpoint and partial record."""
    out = tmp_path / "run.nc"
    name, sets = CASES["dam_break"]
    args = [sys.executable, "-m", "sphlab", "run", str(ROOT / "config" / "scenarios" / name),
            "-o", str(out), "--quiet", "--set", "particles.n_particles=300",
            "--set", "time.t_end=600", "--set", "time.checkpoint_every=0.2",
            "--resume", "--restart-stale"]
    first = subprocess.Popen(args, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "SPHLAB_SERVER": "off"})
    try:
        deadline = time.monotonic() + 120
        while not sibling(out, ".checkpoint").exists():
            assert first.poll() is None and time.monotonic() < deadline, "no checkpoint"
            time.sleep(0.05)
        second = subprocess.run([*args, "--set", "physics.kappa=150"], capture_output=True,
                                text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert "locked by a process writing it" in second.stderr, second.stderr
        assert first.poll() is None, "the first run ended before the second was refused"
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=120) == 143, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()


def test_restart_stale_still_resumes_a_resumable_checkpoint(tmp_path):
    out = _stopped(tmp_path)
    name, sets = CASES["dam_break"]
    proc = subprocess.run([sys.executable, "-m", "sphlab", "run",
                           str(ROOT / "config" / "scenarios" / name), "-o", str(out),
                           "--quiet", *sum((["--set", s] for s in sets), []),
                           "--set", "time.checkpoint_every=60", "--resume", "--restart-stale"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "not resumed" not in proc.stderr, proc.stderr
    with netCDF4.Dataset(out) as ds:
        assert "resumed" in ds.getncattr("history")


def test_restart_stale_needs_resume(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphlab", "run", "-o", str(tmp_path / "r.nc"),
                           "--restart-stale"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "give it with --resume" in proc.stderr
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("case", ["dam_break", "tunnel"])
def test_extend_equals_a_longer_run(case, tmp_path):
    """Every frame of the longer run is in the extended record, bit for bit; the extended
    record also keeps the short run's final frame."""
    short, long_ = tmp_path / "short.nc", tmp_path / "long.nc"
    simulate(_cfg(case), short)
    simulate(_cfg(case, ["time.t_end=0.3"]), long_)
    extended = tmp_path / "extended.nc"
    extend(short, ["time.t_end=0.3"], extended)
    fe, ae = _frames(extended)
    fl, _ = _frames(long_)
    keep = np.isin(fe["step"], fl["step"])
    assert keep.sum() == fl["step"].size and (~keep).sum() <= 1
    assert fe.keys() == fl.keys() and ("serial" in fe) == (case == "tunnel")
    for v in fe:
        got = fe[v][..., keep] if fe[v].ndim == 2 else fe[v][keep]
        assert np.array_equal(got, fl[v], equal_nan=True), v
    assert ae["t_end"] == 0.3 and ae["status"] == "ok" and "extended" in ae["history"]


def test_extend_refuses_other_changes(tmp_path):
    short = tmp_path / "short.nc"
    simulate(_cfg("dam_break"), short)
    before = short.read_bytes()
    with pytest.raises(sphlab.ConfigError, match="physics.kappa"):
        extend(short, ["time.t_end=0.3", "physics.kappa=200"])
    with pytest.raises(sphlab.ConfigError, match="time.t_end"):
        extend(short, ["time.t_end=0.1"])
    assert short.read_bytes() == before


def test_sigterm_keeps_checkpoint_then_resume_cli(tmp_path):
    """The command as a batch system uses it: SIGTERM mid-run -> exit 143, no run.nc, a
    checkpoint; the same command with --resume finishes with the uninterrupted frames."""
    name, sets = CASES["dam_break"]
    # long enough that the signal, 0.5 s after the first frames, comes mid-run on a fast
    # CPU too (at t_end = 1 s it often came as the command was exiting)
    sets = [*sets, "time.t_end=4.0", "time.checkpoint_every=60"]
    args = [sys.executable, "-m", "sphlab", "run", str(ROOT / "config" / "scenarios" / name),
            "--quiet", *sum((["--set", s] for s in sets), [])]
    full = tmp_path / "full.nc"
    subprocess.run([*args, "-o", str(full)], check=True, timeout=300)
    out = tmp_path / "run.nc"
    proc = subprocess.Popen([*args, "-o", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    partial = sibling(out, ".partial")
    while not partial.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert proc.returncode == 143, err
    assert not out.exists() and sibling(out, ".checkpoint").exists()
    done = subprocess.run([*args, "-o", str(out), "--resume"], timeout=300)
    assert done.returncode == 0
    _assert_same_frames(full, out)
    assert sorted(os.listdir(tmp_path)) == ["full.nc", "run.nc"]


def test_an_extension_adds_its_wall_time_to_the_run_s(tmp_path):
    import json

    out = tmp_path / "run.nc"
    simulate(_cfg("dam_break"), out)
    _, before = _frames(out)
    assert json.loads(before["restart_state"])["wall_seconds"] == pytest.approx(
        before["wall_seconds"], abs=2e-3)
    extend(out, ["time.t_end=0.3"])
    _, after = _frames(out)
    assert after["wall_seconds"] > before["wall_seconds"] > 0
    assert json.loads(after["restart_state"])["wall_seconds"] == pytest.approx(
        after["wall_seconds"], abs=2e-3)

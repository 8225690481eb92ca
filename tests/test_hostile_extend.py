"""Hostile input and faults around --extend and --resume: a record that is missing,
empty, truncated, a directory or garbled is refused by name (exit 2, one line, no
traceback, nothing written); a corrupt partial record or an empty checkpoint is refused
rather than resumed; an extension loads one frame, not the record; an extension with
time.checkpoint_every is checkpointed and resumed bit for bit; a signal during a resumed
run keeps the work of the earlier invocations."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import netCDF4
import numpy as np
import pytest
from support import StopAt, check_refused

import sphlab
from sphlab.checkpoint import CheckpointError, RecordError, sibling
from sphlab.runner import Stopped, extend, simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
SETS = ["particles.n_particles=300", "time.t_end=0.15", "time.save_every=4"]
FRAME_VARS = ("time", "step", "g_x", "g_y", "n_active", "mass_in", "mass_out", "active", "x",
              "y", "u", "v", "rho")


def _cfg(extra=()):
    return sphlab.load_config(CONFIG, [*SETS, *extra])


def _frames(path):
    with netCDF4.Dataset(path) as ds:
        return {v: np.array(ds[v][:]) for v in FRAME_VARS}, dict(ds.__dict__)


def _assert_same_frames(a, b):
    fa, _ = _frames(a)
    fb, _ = _frames(b)
    for v in FRAME_VARS:
        assert fa[v].shape == fb[v].shape, v
        assert np.array_equal(fa[v], fb[v], equal_nan=True), v


def _sphlab(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "sphlab", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished record (status ok) of the small dam break."""
    path = tmp_path_factory.mktemp("finished") / "short.nc"
    simulate(_cfg(), path)
    return path


def _set_attr(path, key, value):
    with netCDF4.Dataset(path, "a") as ds:
        if value is None:
            ds.delncattr(key)
        else:
            ds.setncattr(key, value)


def _damaged(src: Path, folder: Path, kind: str) -> str:
    """A hostile --extend input made from the finished record ``src``; its name."""
    if kind == "missing":
        return "nothere.nc"
    if kind == "directory":
        (folder / "adir").mkdir()
        return "adir"
    if kind == "dot":
        return "."
    target = folder / f"{kind}.nc"
    if kind == "empty":
        target.write_bytes(b"")
    elif kind == "truncated":
        target.write_bytes(src.read_bytes()[:20000])
    elif kind == "restart_step":  # an end state that is not the last frame's
        shutil.copyfile(src, target)
        with netCDF4.Dataset(target, "a") as ds:
            counters = json.loads(ds.getncattr("restart_state"))
            counters["step"] -= 3
            ds.setncattr("restart_state", json.dumps(counters))
    else:
        shutil.copyfile(src, target)
        attr, value = {"no_config": ("config", None),
                       "bad_yaml": ("config", "a: [b, : }"),
                       "yaml_not_mapping": ("config", "- just\n- a list\n"),
                       "bad_json": ("restart_state", "{not json"),
                       "number_json": ("restart_state", 5),
                       "json_no_counters": ("restart_state", "{}"),
                       "t_end_text": ("t_end", "soon"),
                       "n_steps_negative": ("n_steps", -5), "n_steps_zero": ("n_steps", 0),
                       "n_steps_fraction": ("n_steps", 1.5),
                       "n_steps_other": ("n_steps", 500), "no_status": ("status", None),
                       "dt_other": ("dt", 0.0005)}[kind]
        _set_attr(target, attr, value)
    return target.name


# (damage, words the message names besides the file)
HOSTILE_RECORDS = [
    ("missing", ["no such file"]),
    ("directory", ["is a directory"]),
    ("dot", ["is a directory"]),
    ("empty", ["empty (0 bytes)"]),
    ("truncated", ["not a readable netCDF file"]),
    ("no_config", ["lacks the attribute 'config'"]),
    ("bad_yaml", ["attribute 'config'", "not valid YAML"]),
    ("yaml_not_mapping", ["attribute 'config'", "expected a YAML mapping"]),
    ("bad_json", ["attribute 'restart_state'", "not valid JSON"]),
    ("number_json", ["attribute 'restart_state'", "JSON object"]),
    ("json_no_counters", ["attribute 'restart_state'", "counter"]),
    ("t_end_text", ["attribute 't_end'", "expected a number"]),
    # the extension counts its steps from n_steps: time had run backwards from a garbled one
    *[(f"n_steps_{k}", ["attribute 'n_steps'", "the step of its last frame and of its end "
                        "state"]) for k in ("negative", "zero", "fraction", "other")],
    ("restart_step", ["its end state (restart_state) is at step", "its last frame at step"]),
    ("no_status", ["has no attribute 'status'", "written by sphlab run"]),
    ("dt_other", ["its attribute 'dt' is 0.0005", "the time step its own config gives"]),
]


@pytest.mark.parametrize("damage,words", HOSTILE_RECORDS, ids=[c[0] for c in HOSTILE_RECORDS])
def test_cli_extend_refuses_a_hostile_record(finished, tmp_path, damage, words):
    """Each bad --extend input: exit 2, one line naming the input (not the output) and
    what is wrong, no traceback, no output and no temporary file left."""
    name = _damaged(finished, tmp_path, damage)
    before = sorted(os.listdir(tmp_path))
    proc = _sphlab("run", "--extend", name, "--set", "time.t_end=0.3", "-o", "y.nc",
                   "--quiet", cwd=tmp_path)
    check_refused(proc, 2, "--extend", repr(name), *words)
    assert "cannot write" not in proc.stderr
    assert sorted(os.listdir(tmp_path)) == before


def test_extend_api_raises_record_error(finished, tmp_path):
    name = _damaged(finished, tmp_path, "bad_json")
    with pytest.raises(RecordError, match="restart_state"):
        extend(tmp_path / name, ["time.t_end=0.3"], tmp_path / "y.nc")
    assert not (tmp_path / "y.nc").exists()


def test_extend_refuses_a_record_with_a_corrupt_frame(finished, tmp_path):
    """A record whose attributes and last frame read but an earlier frame does not is not
    copied into an extension marked ok."""
    bad = tmp_path / "bad.nc"
    shutil.copyfile(finished, bad)
    _corrupt_a_frame(bad, n_frames=_frames(finished)[0]["time"].size - 1)
    with pytest.raises(RecordError, match="cannot be read"):
        extend(bad, ["time.t_end=0.3"], tmp_path / "y.nc")
    assert sorted(os.listdir(tmp_path)) == ["bad.nc"]


def _reads_fully(path, n_frames):
    """An independent check: every variable read whole (its first n_frames frames)."""
    try:
        with netCDF4.Dataset(path) as ds:
            for var in ds.variables.values():
                if "time" in var.dimensions and var.ndim == 2:
                    var[:, :n_frames]
                elif "time" in var.dimensions:
                    var[:n_frames]
                else:
                    var[:]
    except (OSError, RuntimeError):
        return False
    return True


def _corrupt_a_frame(path: Path, n_frames: int) -> None:
    """Flip 300 bytes near the middle of ``path`` (moving on until the file's first
    ``n_frames`` frames no longer read, while it still opens)."""
    data = bytearray(path.read_bytes())
    for start in range(len(data) // 2, len(data) - 300, 997):
        damaged = bytearray(data)
        damaged[start:start + 300] = bytes(b ^ 0xFF for b in damaged[start:start + 300])
        path.write_bytes(bytes(damaged))
        try:
            netCDF4.Dataset(path).close()
        except OSError:
            continue
        if not _reads_fully(path, n_frames):
            return
    pytest.skip("no place found whose damage breaks a frame but not the file's metadata")


def _stopped(tmp_path, extra=(), k=20):
    out = tmp_path / "run.nc"
    with pytest.raises(Stopped):
        simulate(_cfg(["time.checkpoint_every=60", *extra]), out, stop=StopAt(k))
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    return out


def test_resume_refuses_a_corrupt_partial_record(tmp_path):
    out = _stopped(tmp_path)
    partial, ckpt = sibling(out, ".partial"), sibling(out, ".checkpoint")
    with np.load(ckpt) as z:
        n_frames = json.loads(bytes(z["meta"]).decode())["n_frames"]
    assert n_frames >= 3
    _corrupt_a_frame(partial, n_frames)
    damaged = partial.read_bytes()
    with pytest.raises(CheckpointError, match="partial record cannot be read") as info:
        simulate(_cfg(["time.checkpoint_every=60"]), out, resume=True)
    assert str(partial) in str(info.value)
    assert not out.exists() and ckpt.exists() and partial.read_bytes() == damaged


def test_cli_resume_refuses_a_corrupt_partial_record(tmp_path):
    out = _stopped(tmp_path)
    _corrupt_a_frame(sibling(out, ".partial"), 3)
    proc = _sphlab("run", CONFIG, "-o", "run.nc", "--resume", "--quiet",
                   *sum((["--set", s] for s in SETS), []), "--set", "time.checkpoint_every=60",
                   cwd=tmp_path)
    check_refused(proc, 2, "cannot resume", "run.nc.partial", "cannot be read")
    assert not out.exists()


def test_cli_resume_refuses_an_empty_checkpoint(tmp_path):
    out = _stopped(tmp_path)
    sibling(out, ".checkpoint").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        simulate(_cfg(["time.checkpoint_every=60"]), out, resume=True)
    proc = _sphlab("run", CONFIG, "-o", "run.nc", "--resume", "--quiet",
                   *sum((["--set", s] for s in SETS), []), "--set", "time.checkpoint_every=60",
                   cwd=tmp_path)
    check_refused(proc, 2, "cannot resume", "run.nc.checkpoint", "empty")
    assert not out.exists()


def test_extend_reads_one_frame_not_the_record(tmp_path):
    """The extension's memory does not grow with the record: the Python-visible peak
    (numpy arrays are traced) stays well below the record's frame data, which the old
    code loaded whole."""
    short = tmp_path / "short.nc"
    simulate(_cfg(["time.save_every=1", "time.t_end=0.2"]), short)
    frames, attrs = _frames(short)
    n, n_frames = frames["x"].shape
    frame_bytes = n * n_frames * (5 * 8 + 1)  # x y u v rho (f8), active (i1)
    assert frame_bytes > 2e6
    extend(short, ["time.t_end=0.21"], tmp_path / "warm.nc")  # kernels loaded
    tracemalloc.start()
    try:
        extend(short, ["time.t_end=0.21"], tmp_path / "long.nc")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < frame_bytes / 2, (peak, frame_bytes)
    _assert_same_frames(tmp_path / "warm.nc", tmp_path / "long.nc")


def test_extension_stopped_and_resumed_equals_uninterrupted(finished, tmp_path):
    """An extension with time.checkpoint_every stopped twice (SIGTERM) and resumed gives
    the record of one uninterrupted extension, frame for frame."""
    whole = tmp_path / "whole.nc"
    extend(finished, ["time.t_end=0.3"], whole)
    out = tmp_path / "ext.nc"
    sets = ["time.t_end=0.3", "time.checkpoint_every=1e-9"]  # a checkpoint at every step
    with pytest.raises(Stopped) as info:
        extend(finished, sets, out, stop=StopAt(17))
    assert info.value.checkpoint == sibling(out, ".checkpoint")
    assert not out.exists() and sibling(out, ".partial").exists()
    with pytest.raises(Stopped):
        extend(finished, sets, out, stop=StopAt(40), resume=True)
    result = extend(finished, sets, out, resume=True)
    assert result.status == "ok"
    _assert_same_frames(whole, out)
    _, attrs = _frames(out)
    assert attrs["status"] == "ok" and attrs["t_end"] == 0.3
    assert "extended" in attrs["history"] and "resumed at step" in attrs["history"]
    assert sorted(os.listdir(tmp_path)) == ["ext.nc", "whole.nc"]


def test_extension_in_place_resumed(finished, tmp_path):
    record = tmp_path / "run.nc"
    shutil.copyfile(finished, record)
    whole = tmp_path / "whole.nc"
    extend(finished, ["time.t_end=0.3"], whole)
    sets = ["time.t_end=0.3", "time.checkpoint_every=60"]
    before = record.read_bytes()
    with pytest.raises(Stopped):
        extend(record, sets, stop=StopAt(30))
    assert record.read_bytes() == before  # untouched until the extension is complete
    extend(record, sets, resume=True)
    _assert_same_frames(whole, record)
    assert sorted(os.listdir(tmp_path)) == ["run.nc", "whole.nc"]


def test_checkpoints_of_runs_and_extensions_are_not_mixed(finished, tmp_path):
    out = _stopped(tmp_path, ["time.t_end=0.3"])  # a run of the extension's config
    with pytest.raises(CheckpointError, match="made for a run"):
        extend(finished, ["time.t_end=0.3", "time.checkpoint_every=60"], out, resume=True)
    (tmp_path / "run.nc.checkpoint").unlink()
    (tmp_path / "run.nc.partial").unlink()
    with pytest.raises(Stopped):
        extend(finished, ["time.t_end=0.3", "time.checkpoint_every=60"], out,
               stop=StopAt(10))
    with pytest.raises(CheckpointError, match="extension"):
        simulate(_cfg(["time.t_end=0.3", "time.checkpoint_every=60"]), out, resume=True)


def test_cli_extension_sigterm_then_resume(finished, tmp_path):
    """The command as a batch system uses it: an extension with checkpoints killed by
    SIGTERM exits 143 keeping a checkpoint; the same command with --resume finishes it
    with the frames of an uninterrupted extension."""
    args = [sys.executable, "-m", "sphlab", "run", "--extend", str(finished), "--quiet",
            "--set", "time.t_end=1.0", "--set", "time.checkpoint_every=60"]
    whole = tmp_path / "whole.nc"
    subprocess.run([*args, "-o", str(whole)], check=True, timeout=300)
    out = tmp_path / "ext.nc"
    proc = subprocess.Popen([*args, "-o", str(out)], stderr=subprocess.PIPE, text=True)
    partial = sibling(out, ".partial")
    deadline = time.time() + 120
    while not partial.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert partial.exists(), "the extension is not built in its partial record"
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the extension finished before the signal arrived")
    assert proc.returncode == 143, err
    assert "checkpoint kept" in err
    assert not out.exists() and sibling(out, ".checkpoint").exists()
    done = subprocess.run([*args, "-o", str(out), "--resume"], timeout=300)
    assert done.returncode == 0
    _assert_same_frames(whole, out)
    assert sorted(os.listdir(tmp_path)) == ["ext.nc", "whole.nc"]


def test_sigint_during_a_resume_keeps_the_checkpoint(tmp_path):
    """Ctrl-C during a resumed run keeps (refreshes) the checkpoint and partial record of
    the earlier invocations; a later --resume still gives the uninterrupted record."""
    full = tmp_path / "full.nc"
    simulate(_cfg(), full)
    out = _stopped(tmp_path, k=10)
    cfg = _cfg(["time.checkpoint_every=60"])
    with pytest.raises(Stopped) as info:
        simulate(cfg, out, stop=StopAt(15, signal.SIGINT), resume=True)
    assert info.value.signum == signal.SIGINT
    assert info.value.checkpoint == sibling(out, ".checkpoint")
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    simulate(cfg, out, resume=True)
    _assert_same_frames(full, out)
    assert sorted(os.listdir(tmp_path)) == ["full.nc", "run.nc"]


def test_resume_without_checkpoint_every_removes_the_checkpoint(tmp_path):
    """A run resumed with time.checkpoint_every dropped finishes without leaving the
    checkpoint it started from behind."""
    full = tmp_path / "full.nc"
    simulate(_cfg(), full)
    out = _stopped(tmp_path)
    simulate(_cfg(), out, resume=True)
    _assert_same_frames(full, out)
    assert sorted(os.listdir(tmp_path)) == ["full.nc", "run.nc"]


def test_a_repeated_signal_names_the_checkpoint_it_leaves(tmp_path):
    """The at-once exit of a second signal removes what this invocation made and names
    the earlier invocation's checkpoint and partial record it leaves for --resume."""
    made, kept = tmp_path / "made.tmp", tmp_path / "run.nc.checkpoint"
    made.write_text("x")
    kept.write_text("y")
    code = ("import signal, sys\n"
            "from sphlab.signals import StopFlag\n"
            "flag = StopFlag()\n"
            f"flag.remove_on_abort({str(made)!r})\n"
            f"flag.keep_on_abort({str(kept)!r})\n"
            "flag.signum = signal.SIGINT\n"
            "flag._stop_now()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 128 + signal.SIGINT
    assert f"no output written; {kept} kept for --resume" in proc.stderr
    assert not made.exists() and kept.exists()

"""A run that fails with an error (a full disk, memory run out) once a checkpoint of it is
on disk keeps that checkpoint and its partial record, and ``--resume`` then finishes the
record bit for bit as an uninterrupted run; before any checkpoint it leaves nothing."""

import errno
from pathlib import Path

import pytest
from support import StopAt
from test_checkpoint import _assert_same_frames, _cfg

from sphlab.checkpoint import sibling
from sphlab.cli import main
from sphlab.io import RunWriter
from sphlab.runner import Failed, Stopped, simulate


class FailAt:
    """Replaces RunWriter.write_frame: the k-th frame written (counting from 1) raises
    ``error``; the others are written."""

    def __init__(self, monkeypatch, k: int, error: BaseException):
        self.k, self.calls, self.error = k, 0, error
        real = RunWriter.write_frame

        def write_frame(writer, *args, **kwargs):
            self.calls += 1
            if self.calls == self.k:
                raise self.error
            return real(writer, *args, **kwargs)

        monkeypatch.setattr(RunWriter, "write_frame", write_frame)


def _disk_full():
    return OSError(errno.ENOSPC, "No space left on device")


def test_full_disk_after_a_checkpoint_keeps_it_and_resume_finishes(tmp_path, monkeypatch):
    full = tmp_path / "full.nc"
    simulate(_cfg("dam_break"), full)
    out = tmp_path / "run.nc"
    cfg = _cfg("dam_break", ["time.checkpoint_every=1e-9"])  # a checkpoint every step
    with monkeypatch.context() as m:
        FailAt(m, 6, _disk_full())
        with pytest.raises(Failed) as info:
            simulate(cfg, out)
    failed = info.value
    assert isinstance(failed.error, OSError) and failed.error.errno == errno.ENOSPC
    assert failed.checkpoint == sibling(out, ".checkpoint") and failed.checkpoint.exists()
    assert failed.partial == sibling(out, ".partial") and failed.partial.exists()
    assert failed.step == 20  # frames every 4 steps: the 6th is step 20, checkpointed there
    assert not out.exists()
    assert simulate(cfg, out, resume=True).status == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.nc", "run.nc"]
    _assert_same_frames(full, out)


def test_error_in_a_resumed_run_keeps_the_earlier_checkpoint(tmp_path, monkeypatch):
    """The work of an earlier invocation survives an error before this one saves again."""
    full = tmp_path / "full.nc"
    simulate(_cfg("dam_break"), full)
    out = tmp_path / "run.nc"
    cfg = _cfg("dam_break", ["time.checkpoint_every=3600"])  # no checkpoint but the stop's
    with pytest.raises(Stopped):
        simulate(cfg, out, stop=StopAt(9))
    for error in (_disk_full(), RuntimeError("NetCDF: HDF error"), MemoryError()):
        with monkeypatch.context() as m:
            FailAt(m, 2, error)
            with pytest.raises(Failed) as info:
                simulate(cfg, out, resume=True)
        assert info.value.error is error and info.value.step == 9
        assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    simulate(cfg, out, resume=True)
    _assert_same_frames(full, out)


def test_a_bug_keeps_the_checkpoint_and_names_it(tmp_path, monkeypatch):
    out = tmp_path / "run.nc"
    cfg = _cfg("dam_break", ["time.checkpoint_every=1e-9"])
    with monkeypatch.context() as m:
        FailAt(m, 4, ValueError("a bug"))
        with pytest.raises(ValueError, match="a bug") as info:
            simulate(cfg, out)
    assert any("checkpoint of step 12 is kept" in note for note in info.value.__notes__)
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()


def test_error_before_any_checkpoint_leaves_nothing(tmp_path, monkeypatch):
    folder = tmp_path / "new"
    with monkeypatch.context() as m:
        FailAt(m, 3, _disk_full())
        with pytest.raises(OSError):
            simulate(_cfg("dam_break", ["time.checkpoint_every=3600"]), folder / "run.nc")
    assert list(tmp_path.iterdir()) == []  # nor the folder the run made


def _cli_failing(out, monkeypatch, capsys, error):
    """`sphlab run` (checkpointing every step) whose 6th frame raises ``error``: its
    arguments and its stderr, after checking it exited 1."""
    args = ["run", "config/scenarios/dam_break.yaml", "-o", str(out), "--quiet",
            "--set", "particles.n_particles=300", "--set", "time.t_end=0.15",
            "--set", "time.save_every=4", "--set", "time.checkpoint_every=1e-9"]
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    with monkeypatch.context() as m:
        FailAt(m, 6, error)
        assert main(args) == 1
    return args, capsys.readouterr().err.strip()


def test_cli_names_the_kept_checkpoint(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run.nc"
    args, err = _cli_failing(out, monkeypatch, capsys, _disk_full())
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for words in ("is full", "checkpoint of step 20 is kept", str(sibling(out, ".checkpoint")),
                  str(sibling(out, ".partial")), "--resume"):
        assert words in err, (words, err)
    assert main([*args, "--resume"]) == 0 and out.exists()
    assert not sibling(out, ".checkpoint").exists()


def test_ctrl_c_through_the_api_keeps_a_resumed_run_s_work(tmp_path, monkeypatch):
    """Without a stop flag a Ctrl-C is a KeyboardInterrupt: a resumed run keeps the
    earlier invocations' checkpoint and partial record, a fresh one leaves nothing."""
    out = tmp_path / "run.nc"
    cfg = _cfg("dam_break", ["time.checkpoint_every=3600"])
    with pytest.raises(Stopped):
        simulate(cfg, out, stop=StopAt(9))
    with monkeypatch.context() as m:
        FailAt(m, 2, KeyboardInterrupt())
        with pytest.raises(KeyboardInterrupt):
            simulate(cfg, out, resume=True)
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    fresh = tmp_path / "fresh" / "run.nc"
    with monkeypatch.context() as m:
        FailAt(m, 2, KeyboardInterrupt())
        with pytest.raises(KeyboardInterrupt):
            simulate(_cfg("dam_break", ["time.checkpoint_every=1e-9"]), fresh)
    assert not (tmp_path / "fresh").exists()


def test_cli_names_an_error_that_is_not_the_disk_s(tmp_path, monkeypatch, capsys):
    _, err = _cli_failing(tmp_path / "run.nc", monkeypatch, capsys,
                          RuntimeError("concurrent access to the threading layer"))
    assert "the run failed (RuntimeError: concurrent access" in err, err
    assert "cannot write" not in err and "checkpoint of step 20 is kept" in err


class FillsAt:
    """shutil.disk_usage as seen by the record's writer: from its k-th call (a frame) on,
    the disk has 100 bytes free, as when another program filled it."""

    def __init__(self, monkeypatch, k: int):
        import shutil
        from collections import namedtuple

        import sphlab.io

        self.k, self.calls, real = k, 0, shutil.disk_usage
        usage = namedtuple("usage", "total used free")

        def disk_usage(path):
            self.calls += 1
            got = real(path)
            return usage(got.total, got.total - 100, 100) if self.calls >= self.k else got

        monkeypatch.setattr(sphlab.io.shutil, "disk_usage", disk_usage)


def test_a_disk_filled_during_the_run_is_found_at_the_next_frame(tmp_path, monkeypatch):
    """HDF5 keeps frames in its cache: a disk another program filled was found only when
    the record was closed, after the whole run. Now the frame after it fails: without a
    checkpoint nothing is left, with one it is kept and --resume finishes the run (the
    same frames as a run never stopped)."""
    full = tmp_path / "full.nc"
    simulate(_cfg("dam_break"), full)
    fresh = tmp_path / "fresh" / "run.nc"
    with monkeypatch.context() as m:
        fills = FillsAt(m, 4)
        with pytest.raises(OSError) as info:
            simulate(_cfg("dam_break", ["time.checkpoint_every=3600"]), fresh)
    assert info.value.errno == errno.ENOSPC and fills.calls == 4  # the 4th frame, not the end
    assert not fresh.parent.exists()
    out = tmp_path / "run.nc"
    cfg = _cfg("dam_break", ["time.checkpoint_every=1e-9"])
    with monkeypatch.context() as m:
        FillsAt(m, 6)
        with pytest.raises(Failed) as info:
            simulate(cfg, out)
    assert info.value.error.errno == errno.ENOSPC
    assert sibling(out, ".checkpoint").exists() and sibling(out, ".partial").exists()
    assert simulate(cfg, out, resume=True).status == "ok"
    _assert_same_frames(full, out)

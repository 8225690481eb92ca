"""sphlab run --append-log: every invocation appends a header, what it printed and an exit
line; a path the run reads or writes is refused naming the option, with nothing written;
a traceback and an at-once stop reach the log too."""

import errno
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphlab.cli import main
from sphlab.runlog import _Tee

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
TINY = ["--set", "particles.n_particles=200", "--set", "time.t_end=0.02"]
HEADER = re.compile(r"^== \d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ started on \S+ \(pid \d+[^)]*\): "
                    r"sphlab run .*$", re.M)
EXIT = re.compile(r"^== \S+ ended after [\d.]+ s: exit (\d+) \((.*)\)$", re.M)


def test_each_invocation_appends_its_messages_between_header_and_exit_line(tmp_path, capsys):
    out, log = tmp_path / "run.nc", tmp_path / "logs" / "run.attempts.log"
    assert main(["run", CONFIG, "-o", str(out), *TINY, "--append-log", str(log)]) == 0
    first = capsys.readouterr().err
    assert re.search(r"sphlab: step (\d+)/\1 \(100%\)", first)  # still on stderr
    assert "sphlab: wrote" in first
    assert main(["run", CONFIG, "-o", str(out), *TINY, "--set", "physics.kappa=-1",
                 "--append-log", str(log)]) == 2
    second = capsys.readouterr().err
    text = log.read_text()
    assert len(HEADER.findall(text)) == 2, text
    assert EXIT.findall(text) == [("0", "ok"), ("2", "bad config or usage")], text
    one, two = HEADER.split(text)[1:]
    assert first.strip() and first.strip() in one  # each message of the run, in its part
    assert second.strip() in two and "physics.kappa: got -1.0" in two


def _refused(capsys, argv, tmp_path, before):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    return err


@pytest.mark.parametrize("which", ["config", "output", "checkpoint", "partial", "directory"])
def test_a_log_the_run_reads_or_writes_is_refused(tmp_path, capsys, which):
    config = tmp_path / "cfg.yaml"
    config.write_text(Path(CONFIG).read_text())
    out = tmp_path / "run.nc"
    (tmp_path / "d").mkdir()
    log = {"config": config, "output": out, "checkpoint": tmp_path / "run.nc.checkpoint",
           "partial": tmp_path / "run.nc.partial", "directory": tmp_path / "d"}[which]
    before = sorted(p.name for p in tmp_path.iterdir())
    err = _refused(capsys, ["run", str(config), "-o", str(out), *TINY, "--append-log",
                            str(log)], tmp_path, before)
    expected = ("is a directory; expected a regular file path" if which == "directory"
                else "is one of the files the run reads or writes; expected a different file")
    assert f"sphlab: --append-log: {str(log)!r} {expected}" in err, err
    assert config.read_text() == Path(CONFIG).read_text()


def test_the_extended_record_is_not_a_log(tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["run", CONFIG, "-o", str(out), *TINY, "--quiet"]) == 0
    size = out.stat().st_size
    err = _refused(capsys, ["run", "--extend", str(out), "-o", str(tmp_path / "long.nc"),
                            "--set", "time.t_end=0.04", "--append-log", str(out)],
                   tmp_path, ["run.nc"])
    assert "--append-log" in err and "reads or writes" in err
    assert out.stat().st_size == size


def test_an_error_leaving_the_command_puts_its_traceback_in_the_log(tmp_path, monkeypatch):
    import sphlab.runner

    def broken(*args, **kwargs):
        raise ValueError("a defect of the code")

    monkeypatch.setattr(sphlab.runner, "simulate", broken)
    log = tmp_path / "a.log"
    with pytest.raises(ValueError, match="a defect"):
        main(["run", CONFIG, "-o", str(tmp_path / "r.nc"), *TINY, "--append-log", str(log)])
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "in broken" in text
    assert text.rstrip().endswith("ended by ValueError: a defect of the code")
    assert not isinstance(sys.stderr, _Tee) and not isinstance(sys.stdout, _Tee)  # removed


def test_an_at_once_stop_says_so_in_the_log(tmp_path):
    """SIGTERM, then Ctrl-C: the run stops at once; its message reaches the log as well
    as stderr, and there is no exit line (the process ended in the signal handler)."""
    out, log = tmp_path / "run.nc", tmp_path / "a.log"
    env = {**os.environ, "SPHLAB_SERVER": "off"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "sphlab", "run", CONFIG, "-o", str(out), "--threads", "1",
         "--set", "particles.n_particles=300", "--set", "time.t_end=3.0", "--set",
         "time.checkpoint_every=0.02", "--append-log", str(log)],
        stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 120
    while not out.with_name("run.nc.checkpoint").exists():
        assert time.time() < deadline and proc.poll() is None, "no checkpoint came"
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143, err
    text = log.read_text()
    assert len(HEADER.findall(text)) == 1, text
    said = [line for line in err.splitlines() if "stopped at once" in line]
    exits = EXIT.findall(text)
    if exits:  # the stop was done (and its exit line written) before the Ctrl-C acted
        assert exits == [("143", "terminated (SIGTERM)")], text
    else:  # the Ctrl-C stopped the run at once: its message, and no exit line
        assert said and said[0] in text, (err, text)


class _FillingUp:
    """A log file whose disk fills up after ``room`` writes (ENOSPC)."""

    def __init__(self, handle, room):
        self.handle, self.room = handle, room

    def write(self, text):
        self.room -= 1
        if self.room < 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.handle.write(text)

    def flush(self):
        self.handle.flush()

    def fileno(self):
        return self.handle.fileno()

    def close(self):
        self.handle.close()


@pytest.mark.parametrize("room", [0, 3])
def test_a_log_that_cannot_be_written_does_not_stop_the_run(tmp_path, capsys, monkeypatch,
                                                           room):
    """room 0: the header cannot be written: exit 1 naming the log, no run, no log file
    or directory left. room 3: the disk fills up during the run: one warning, the run
    finishes (exit 0, its record written), stderr keeps every message."""
    import sphlab.runlog

    real_open = open
    monkeypatch.setattr(sphlab.runlog, "open", lambda *a, **k: _FillingUp(real_open(*a, **k),
                                                                           room),
                        raising=False)
    out, log = tmp_path / "run.nc", tmp_path / "logs" / "a.log"
    code = main(["run", CONFIG, "-o", str(out), *TINY, "--append-log", str(log)])
    err = capsys.readouterr().err
    if room == 0:
        assert code == 1 and f"--append-log: cannot append to {str(log)!r}" in err, err
        assert "No space left on device" in err
        assert sorted(p.name for p in tmp_path.iterdir()) == []
        return
    assert code == 0 and out.exists(), err
    assert err.count("the rest is not appended") == 1, err
    assert f"--append-log: writing {str(log)!r} failed (No space left on device)" in err
    assert "sphlab: wrote" in err and re.search(r"sphlab: step (\d+)/\1 \(100%\)", err)
    assert HEADER.findall(log.read_text())


def test_the_log_cannot_be_where_the_output_is_redirected(tmp_path):
    log = tmp_path / "run.log"
    with open(log, "w") as redirected:
        proc = subprocess.run([sys.executable, "-m", "sphlab", "run", CONFIG, "-o",
                               str(tmp_path / "r.nc"), *TINY, "--append-log", str(log)],
                              stdout=redirected, stderr=subprocess.STDOUT,
                              env={**os.environ, "SPHLAB_SERVER": "off"})
    assert proc.returncode == 2
    assert (f"sphlab: --append-log: {str(log)!r} is the command's standard output already"
            in log.read_text())
    assert not (tmp_path / "r.nc").exists()


def test_a_progress_bar_on_a_terminal_stays_out_of_the_log(tmp_path):
    import pty

    main_fd, term = pty.openpty()
    log = tmp_path / "a.log"
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", CONFIG, "-o",
                             str(tmp_path / "r.nc"), "--set", "particles.n_particles=200",
                             "--set", "time.t_end=0.3", "--append-log", str(log)],
                            stderr=term, env={**os.environ, "SPHLAB_SERVER": "off"})
    os.close(term)
    seen = b""
    while True:
        try:
            chunk = os.read(main_fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    assert proc.wait(timeout=120) == 0
    os.close(main_fd)
    assert b"step/s" in seen or b"steps/s" in seen or b"\r" in seen  # a bar was drawn
    text = log.read_text()
    assert "\r" not in text and "step/s" not in text, text
    assert "sphlab: wrote" in text and EXIT.findall(text) == [("0", "ok")]


def test_an_at_once_stop_reaches_every_sink_told(tmp_path):
    """StopFlag.also_tell: a repeated signal's message goes to stderr and to the told
    sink; a sink closed in the meantime (fileno -1) is skipped."""
    script = f"""
import os, signal, time
from sphlab.signals import StopFlag

class Sink:
    def __init__(self, path, open_):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND) if open_ else -1
    def fileno(self):
        return self.fd

flag = StopFlag()
with flag.installed():
    flag.also_tell(Sink({str(tmp_path / 'told.log')!r}, True))
    flag.also_tell(Sink({str(tmp_path / 'closed.log')!r}, False))
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.01)
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 143, proc.stderr
    said = "sphlab: terminated (SIGTERM) (twice); stopped at once, no output written\n"
    assert proc.stderr == said
    assert (tmp_path / "told.log").read_text() == said
    assert not (tmp_path / "closed.log").exists()


def test_compile_appends_its_log_too(tmp_path, capsys, monkeypatch):
    """sphlab compile --append-log (the warm-up job's): header, its messages, exit line;
    a directory is refused before anything is compiled."""
    import sphlab.precompile

    monkeypatch.setattr(sphlab.precompile, "compile_kernels",
                        lambda entries, jobs, progress=None: [("k", None, "cached")])
    log = tmp_path / "w.attempts.log"
    assert main(["compile", "--jobs", "1", "--append-log", str(log)]) == 0
    text = log.read_text()
    assert re.match(r"== \S+ started on \S+ \(pid \d+[^)]*\): sphlab compile --jobs 1", text)
    assert "1 kernels ready (0 compiled, 1 loaded from numba's cache" in text
    assert EXIT.findall(text) == [("0", "ok")]
    monkeypatch.setattr(sphlab.precompile, "compile_kernels", None)  # never reached
    assert main(["compile", "--append-log", str(tmp_path)]) == 2
    assert f"--append-log: {str(tmp_path)!r} is a directory" in capsys.readouterr().err


def test_a_swallowed_signal_gives_the_same_exit_in_the_log_and_the_process(tmp_path,
                                                                          monkeypatch):
    """A compile that ends although a SIGTERM came (its exception lost in a C extension)
    exits 143, and its attempts log says so with the reason (it said exit 0)."""
    from support import swallow_a_signal

    import sphlab.cli as C

    def swallowing(args):
        swallow_a_signal(signal.SIGTERM)
        return 0

    monkeypatch.setattr(C, "_compile", swallowing)
    log = tmp_path / "job.attempts.log"
    assert main(["compile", "--append-log", str(log)]) == 143
    text = log.read_text()
    assert "terminated (SIGTERM), seen only as the command ended" in text
    assert re.search(r"ended after [\d.]+ s: exit 143 ", text), text


def test_a_log_that_is_a_symbolic_link_is_appended_through_it(tmp_path, capsys):
    """A log is appended to in place, so a link to it is fine (a run's output, renamed onto
    its path, is refused as a link)."""
    real = tmp_path / "logs" / "job.log"
    real.parent.mkdir()
    real.write_text("earlier\n")
    link = tmp_path / "job.log"
    link.symlink_to(real)
    assert main(["run", CONFIG, "-o", str(tmp_path / "r.nc"), *TINY, "--quiet",
                 "--append-log", str(link)]) == 0
    assert link.is_symlink() and real.read_text().startswith("earlier\n")
    assert len(real.read_text().splitlines()) > 1
    assert main(["run", CONFIG, "-o", str(link), *TINY, "--quiet"]) == 2
    assert "is a symbolic link" in capsys.readouterr().err

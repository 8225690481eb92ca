"""sphlab run --append-log: every invocation appends a header, what it printed and an exit
line; a path the run reads or writes is refused naming the option, with nothing written;
a traceback and an at-once stop reach the log too."""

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
    if said:  # the Ctrl-C came before the stop was done
        assert said[0] in text and not EXIT.findall(text), text
    else:  # the stop was done first: the exit line says so
        assert EXIT.findall(text) == [("143", "terminated (SIGTERM)")], text

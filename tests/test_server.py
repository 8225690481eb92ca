"""`sphlab run` through a warm server (sphlab.launch, sphlab.serving, sphlab.server): the
same records, messages, exit codes and signal handling as a run in its own process."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import sphlab
from sphlab import launch, server, serving

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
SMALL = ["--set", "particles.n_particles=400", "--set", "time.t_end=0.05"]
VARIABLES = ("x", "y", "u", "v", "rho", "time", "fluid")


@pytest.fixture
def srv(tmp_path):
    """An environment with its own server directory, and a server started in it (by a
    first run, as a user's first run starts one); stopped afterwards."""
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(tmp_path / "srv"),
           "SPHLAB_SERVER_IDLE": "120"}
    env.pop("SLURM_JOB_ID", None)
    first = sphlab_run(env, ["-o", str(tmp_path / "first.nc"), "--quiet", *SMALL])
    assert first.returncode == 0, first.stderr
    deadline = time.monotonic() + 120
    while not list((tmp_path / "srv").glob("*.sock")):
        assert time.monotonic() < deadline, _logs(tmp_path / "srv")
        time.sleep(0.1)
    yield env, tmp_path / "srv"
    subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                   capture_output=True, timeout=60)


def _logs(folder: Path) -> str:
    return "\n".join(p.read_text() for p in sorted(folder.glob("*.log")))


def served_runs(folder: Path) -> list[str]:
    return [line for line in _logs(folder).splitlines() if "] run " in line]


def sphlab_run(env, args, **kw):
    return subprocess.run([sys.executable, "-m", "sphlab", "run", *args], env=env,
                          capture_output=True, text=True, timeout=300, **kw)


def same_record(a: Path, b: Path) -> None:
    import netCDF4

    with netCDF4.Dataset(a) as da, netCDF4.Dataset(b) as db:
        for v in VARIABLES:
            assert np.array_equal(np.ma.filled(da[v][:], np.nan),
                                  np.ma.filled(db[v][:], np.nan), equal_nan=True), v


@pytest.mark.parametrize("threads", [1, 2])
def test_served_run_is_the_run_of_its_own_process(srv, tmp_path, threads):
    env, folder = srv
    args = [CONFIG, *SMALL, "--threads", str(threads)]
    own = sphlab_run({**env, "SPHLAB_SERVER": "off"}, ["-o", str(tmp_path / "own.nc"), *args])
    before = len(served_runs(folder))
    served = sphlab_run(env, ["-o", str(tmp_path / "served.nc"), *args])
    assert own.returncode == served.returncode == 0, served.stderr
    assert len(served_runs(folder)) == before + 1, _logs(folder)
    assert "exit 0" in served_runs(folder)[-1]
    same_record(tmp_path / "own.nc", tmp_path / "served.nc")
    # the same messages (the output name and the seconds aside)
    def strip(text):
        return [line.split(" (")[0].replace("served", "own") for line in text.splitlines()]
    assert strip(served.stderr) == strip(own.stderr)
    import netCDF4

    with netCDF4.Dataset(tmp_path / "served.nc") as ds:
        assert ds.getncattr("numba_threads") == threads
        assert f"sphlab run -o {tmp_path / 'served.nc'} {CONFIG}" in ds.getncattr("history")


@pytest.mark.parametrize("args, code, words", [
    (["--set", "physics.kappa=-1"], 2, "config error: physics.kappa: got -1.0"),
    (["--set", "particles.n_particles=200", "--set", "physics.kappa=1e6", "--set",
      "time.dt=1e-3", "--quiet"], 3, "UNSTABLE"),
    (["--threads", "99"], 2, "--threads: got 99"),
])
def test_served_errors_and_exit_codes_are_those_of_a_run(srv, tmp_path, args, code, words):
    env, folder = srv
    out = tmp_path / "x.nc"
    own = sphlab_run({**env, "SPHLAB_SERVER": "off"}, ["-o", str(out), CONFIG, *args])
    if out.exists():
        out.rename(tmp_path / "own.nc")
    served = sphlab_run(env, ["-o", str(out), CONFIG, *args])
    assert own.returncode == served.returncode == code
    assert words in served.stderr and served.stderr == own.stderr
    assert f"exit {code}" in served_runs(folder)[-1]
    assert out.exists() == (code == 3)


def test_a_served_run_appends_its_log_as_its_own_process_does(srv, tmp_path):
    """--append-log in a served run: the same messages reach the file (the header's pid
    is the run's), between a header and an exit line."""
    env, folder = srv
    logs = {}
    for how, e in (("own", {**env, "SPHLAB_SERVER": "off"}), ("served", env)):
        log = tmp_path / f"{how}.log"
        before = len(served_runs(folder))
        proc = sphlab_run(e, ["-o", str(tmp_path / "x.nc"), CONFIG, *SMALL, "--append-log",
                              str(log)])
        assert proc.returncode == 0, proc.stderr
        assert len(served_runs(folder)) == before + (how == "served")
        text = log.read_text()
        assert proc.stderr.strip() in text and text.rstrip().endswith("exit 0 (ok)")
        logs[how] = [line.split(" (")[0] for line in text.splitlines()[1:-1]]
    assert logs["own"] == logs["served"]


def test_relative_paths_umask_and_environment_are_the_clients(srv, tmp_path):
    env, folder = srv
    work = tmp_path / "work"
    work.mkdir()
    (work / "c.yaml").write_text("physics:\n  kappa: 800.0\n")
    proc = subprocess.run(f"umask 077 && {sys.executable} -m sphlab run c.yaml -o out.nc "
                          + " ".join(SMALL) + " --quiet", shell=True, cwd=work, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "exit 0" in served_runs(folder)[-1]
    assert (work / "out.nc").stat().st_mode & 0o777 == 0o600
    with sphlab.open_run(work / "out.nc") as ds:
        assert ds.attrs["kappa"] == 800.0


def test_a_bad_search_or_forces_setting_is_named(tmp_path):
    env = {**os.environ, "SPHLAB_SERVER": "off", "SPHLAB_SEARCH": "fastest"}
    bad = sphlab_run(env, ["-o", str(tmp_path / "s.nc"), *SMALL, "--quiet"])
    assert bad.returncode == 2
    assert "SPHLAB_SEARCH: got 'fastest'; expected block, lut, plain or auto" in bad.stderr
    assert not (tmp_path / "s.nc").exists()
    env = {**os.environ, "SPHLAB_SERVER": "off", "SPHLAB_FORCES": "fastest"}
    bad = sphlab_run(env, ["-o", str(tmp_path / "s.nc"), *SMALL, "--quiet"])
    assert bad.returncode == 2
    assert "SPHLAB_FORCES: got 'fastest'; expected blocks, pairs or auto" in bad.stderr
    assert not (tmp_path / "s.nc").exists()


def test_closed_standard_output(srv, tmp_path):
    env, folder = srv
    for mode in ("auto", "off"):
        out = tmp_path / f"{mode}.nc"
        proc = subprocess.run(f"{sys.executable} -m sphlab run -o {out} "
                              + " ".join(SMALL) + " >&-", shell=True, cwd=ROOT,
                              env={**env, "SPHLAB_SERVER": mode}, capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, (mode, proc.stderr)
        assert out.exists()
    assert "exit 0" in served_runs(folder)[-1] and str(tmp_path / "auto.nc") in \
        served_runs(folder)[-1]


def test_a_directory_that_holds_a_module_of_the_server_is_refused(srv, tmp_path):
    env, folder = srv
    work = tmp_path / "work"
    (work / "yaml").mkdir(parents=True)
    (work / "yaml" / "__init__.py").write_text("raise ImportError('the shadow yaml')\n")
    args = ["-o", "out.nc", *SMALL, "--quiet"]
    served = sphlab_run(env, args, cwd=work)
    own = sphlab_run({**env, "SPHLAB_SERVER": "off"}, args, cwd=work)
    assert "holds 'yaml/__init__.py'" in _logs(folder)
    assert served.returncode == own.returncode != 0  # both import the shadow
    assert "the shadow yaml" in served.stderr and "the shadow yaml" in own.stderr


def test_sigterm_reaches_the_run_and_nothing_is_written(srv, tmp_path):
    env, folder = srv
    out = tmp_path / "long.nc"
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", "-o", str(out), "--set",
                             "time.t_end=20"], env=env, stderr=subprocess.PIPE, text=True)
    _wait_for_progress(proc)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM); no output written" in err
    assert not out.exists() and not list(tmp_path.glob("long.nc*"))
    assert "exit 143" in served_runs(folder)[-1]


def test_a_second_signal_stops_the_run_at_once(srv, tmp_path):
    env, folder = srv
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", "-o",
                             str(tmp_path / "twice.nc"), "--set", "time.t_end=20"], env=env,
                            stderr=subprocess.PIPE, text=True)
    _wait_for_progress(proc)
    os.kill(proc.pid, signal.SIGINT)
    os.kill(proc.pid, signal.SIGTERM)  # both arrive: the run stops at once
    err = proc.communicate(timeout=120)[1]
    # Sent microseconds apart, the two have no order the run can know: either may land
    # on any of the run's threads, Linux runs the C handlers of signals pending together
    # highest number first, and CPython then runs their Python handlers in number order.
    # The one taken first names the stop and gives the exit code; either may be it.
    words = {130: "interrupted", 143: "terminated (SIGTERM)"}
    assert proc.returncode in words, err
    assert f"sphlab: {words[proc.returncode]} (twice); stopped at once, no output written" \
        in err, err
    assert f"exit {proc.returncode}" in served_runs(folder)[-1]
    assert not list(tmp_path.glob("*twice.nc*"))


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def _until(check, what, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not check():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def _served_job(env, out, t_end):
    """A served `sphlab run` started as a shell's job, and the pid of its run process
    under the server. The job has a process group of its own in this session: not
    orphaned, so SIGTSTP stops it (in an orphaned group the kernel drops SIGTSTP, and
    neither the command nor its run stops, as with a run in its own process)."""
    (info,) = serving_servers(env)

    def server_runs():
        return [r for m in _children(info["pid"]) for r in _children(m)]

    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", "-o", str(out),
                             "--set", f"time.t_end={t_end}", "--quiet"],
                            env=env, process_group=0)
    runs = []

    def find_run():
        runs[:] = server_runs()
        return bool(runs)

    _until(find_run, "no run process under the server")
    return proc, runs[0]


def test_ctrl_z_stops_the_run_and_fg_continues_it(srv, tmp_path):
    env, folder = srv
    proc, run = _served_job(env, tmp_path / "z.nc", "3")
    os.kill(proc.pid, signal.SIGTSTP)
    _until(lambda: _state(run) == "T" and _state(proc.pid) == "T", "not stopped")
    time.sleep(0.5)
    assert _state(run) == "T"  # and stays stopped
    os.kill(proc.pid, signal.SIGCONT)
    _until(lambda: _state(run) != "T", "the run was not continued")
    assert proc.wait(timeout=300) == 0
    assert (tmp_path / "z.nc").exists()


def test_a_stopped_run_whose_client_is_killed_ends(srv, tmp_path):
    env, folder = srv
    proc, run = _served_job(env, tmp_path / "k.nc", "20")
    n = len(served_runs(folder))
    # stopped once it writes (its signal handlers are set by then; a run stopped and
    # killed before that dies of the signal, exit -15, before it has written anything)
    _until(lambda: list(tmp_path.glob("*k.nc*")), "the run did not start writing", 60)
    os.kill(proc.pid, signal.SIGTSTP)
    _until(lambda: _state(run) == "T", "the run was not stopped")
    proc.kill()  # Ctrl-Z, then kill -9 %1: the run must not stay stopped for ever
    proc.wait()
    _until(lambda: len(served_runs(folder)) > n, "the stopped run did not end", 60)
    assert "exit 143" in served_runs(folder)[-1]
    assert not list(tmp_path.glob("*k.nc*"))


def test_a_run_killed_outright_ends_its_client_alike(srv, tmp_path):
    """The run process under the server killed by SIGKILL (the OOM killer): the client
    ends by SIGKILL too, as a run in its own process would, without a traceback (setting
    a handler for SIGKILL raised OSError)."""
    env, folder = srv
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", "-o",
                             str(tmp_path / "oom.nc"), "--set", "time.t_end=20", "--quiet"],
                            env=env, stderr=subprocess.PIPE, text=True)
    (info,) = serving_servers(env)
    runs = []

    def find_run():
        runs[:] = [r for m in _children(info["pid"]) for r in _children(m)]
        return bool(runs)

    _until(find_run, "no run process under the server")
    _until(lambda: list(tmp_path.glob("*oom.nc*")), "the run did not start writing", 60)
    os.kill(runs[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, (proc.returncode, err)
    assert "Traceback" not in err, err


def serving_servers(env):
    """The servers of ``env``'s server directory (as `sphlab server status` sees them)."""
    out = subprocess.run([sys.executable, "-c", "import json, sphlab.serving as s; "
                          "print(json.dumps(s.servers()))"], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout)


def test_a_changed_module_makes_the_server_refuse_and_exit(tmp_path):
    """A module the server imported (here a sitecustomize on PYTHONPATH) changes on
    disk: the next run is refused, runs in its own process, and the server exits."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text("VALUE = 1\n")
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(tmp_path / "srv"),
           "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    env.pop("SLURM_JOB_ID", None)
    args = ["-o", str(tmp_path / "x.nc"), *SMALL, "--quiet"]
    try:
        assert sphlab_run(env, args).returncode == 0
        _until(lambda: list((tmp_path / "srv").glob("*.sock")), "no server", 120)
        assert sphlab_run(env, args).returncode == 0
        assert len(served_runs(tmp_path / "srv")) == 1
        (site / "sitecustomize.py").write_text("VALUE = 22\n")
        assert sphlab_run(env, args).returncode == 0
        text = _logs(tmp_path / "srv")
        assert f"stale: {site / 'sitecustomize.py'} changed on disk" in text
        assert len(served_runs(tmp_path / "srv")) == 1
        _until(lambda: "exiting: stopped (SIGTERM)" in _logs(tmp_path / "srv"),
               "the stale server did not exit")
    finally:
        subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                       capture_output=True, timeout=60)


def test_a_server_that_cannot_serve_is_not_started_again(tmp_path):
    """A socket name longer than AF_UNIX allows: the server says so in its .failed file,
    and the next runs (in their own processes) start no other within the hour."""
    folder = tmp_path / ("d" * 100)
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(folder)}
    env.pop("SLURM_JOB_ID", None)
    args = ["-o", str(tmp_path / "x.nc"), *SMALL, "--quiet"]
    assert sphlab_run(env, args).returncode == 0
    _until(lambda: list(folder.glob("*.failed")), "no .failed file", 60)
    (failed,) = folder.glob("*.failed")
    assert "AF_UNIX allows 107" in json.loads(failed.read_text())["why"]
    _until(lambda: not list(folder.glob("*.lock")), "the failed server did not exit")
    assert sphlab_run(env, args).returncode == 0
    time.sleep(1.0)
    assert not list(folder.glob("*.lock")) and not list(folder.glob("*.sock"))


def test_a_killed_client_ends_its_run(srv, tmp_path):
    env, folder = srv
    out = tmp_path / "orphan.nc"
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", "-o", str(out), "--set",
                             "time.t_end=20"], env=env, stderr=subprocess.PIPE, text=True)
    _wait_for_progress(proc)
    n = len(served_runs(folder))
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 60
    while len(served_runs(folder)) == n:
        assert time.monotonic() < deadline, _logs(folder)
        time.sleep(0.1)
    assert "exit 143" in served_runs(folder)[-1]  # SIGTERM from its monitor
    assert not list(tmp_path.glob("orphan.nc*"))


def _wait_for_progress(proc):
    """Until the run printed its first progress line (it has started stepping)."""
    line = proc.stderr.readline()
    assert "step" in line, line


def test_a_client_of_another_identity_is_refused(srv, tmp_path, monkeypatch):
    env, folder = srv
    (sock,) = folder.glob("*.sock")
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    conn.connect(str(sock))
    for name in set(os.environ) - set(env):
        monkeypatch.delenv(name)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    ident = serving.identity()
    ident["env"] = [*ident["env"], ["SPHLAB_TEST_ONLY", "1"]]
    fds = [os.open(os.devnull, os.O_RDWR) for _ in range(3)] + [os.open(".", os.O_RDONLY)]
    serving.send_message(conn, {"identity": ident, "argv": ["sphlab", "run"], "env": {},
                               "umask": 0o22}, fds)
    reply, _ = serving.Reader(conn)()
    conn.close()
    for fd in fds:
        os.close(fd)
    assert reply["ready"] is False
    assert "identity differs in env: SPHLAB_TEST_ONLY" in reply["why"]


def test_status_and_stop(srv):
    env, folder = srv
    status = subprocess.run([sys.executable, "-m", "sphlab", "server", "status"], env=env,
                            capture_output=True, text=True)
    assert status.returncode == 0 and "running: server" in status.stdout
    assert "(serving)" in status.stdout
    stop = subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                          capture_output=True, text=True)
    assert stop.returncode == 0 and "stopped: server" in stop.stdout
    assert not list(folder.glob("*.sock"))
    after = subprocess.run([sys.executable, "-m", "sphlab", "server", "status"], env=env,
                           capture_output=True, text=True)
    assert "no servers" in after.stdout
    assert "exiting: stopped (SIGTERM)" in _logs(folder)


# --- the parts, without a server -------------------------------------------------------

def test_identity_names_the_process_and_its_key_follows_it(monkeypatch):
    a = serving.identity()
    assert a == json.loads(json.dumps(a))  # as the socket carries it
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    b = serving.identity()
    monkeypatch.setenv("OLDPWD", "/somewhere/else")  # volatile: the same server
    monkeypatch.setenv("SPHLAB_RERUN_COMMAND", "snakemake -j2 --configfile mine.yaml")
    c = serving.identity()  # each study's command line: still the same server
    assert serving.key_of(a) != serving.key_of(b) == serving.key_of(c)
    assert len(serving.key_of(a)) == 16
    files = {f[0] for f in a["files"]}
    assert {"launch.py", "server.py", "kernel_signatures.json"} <= files


def test_a_process_that_cannot_see_its_namespaces_uses_no_server(tmp_path, monkeypatch):
    """A sandbox that hides /proc/self/ns: two such processes would have the same
    identity, so the command runs in its own process and starts no server."""
    listdir = os.listdir

    def hidden(path="."):
        if str(path) == "/proc/self/ns":
            raise PermissionError(13, "Permission denied", str(path))
        return listdir(path)

    monkeypatch.setattr(os, "listdir", hidden)
    with pytest.raises(OSError):
        serving.identity()
    monkeypatch.setattr(os, "listdir", listdir)
    serving.identity()  # readable again
    real_open = open

    def no_cgroup(path, *args, **kw):
        if str(path) == "/proc/self/cgroup":
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, *args, **kw)

    monkeypatch.setattr("builtins.open", no_cgroup)
    with pytest.raises(OSError):
        serving.identity()
    monkeypatch.setattr("builtins.open", real_open)
    monkeypatch.setattr(os, "listdir", hidden)
    monkeypatch.setenv("SPHLAB_SERVER", "auto")
    monkeypatch.setenv("SPHLAB_SERVER_DIR", str(tmp_path / "srv"))
    monkeypatch.delenv("SLURM_JOB_ID", raising=False)
    started = []
    monkeypatch.setattr(launch, "start_server", lambda *a: started.append(a) or True)
    out = tmp_path / "own.nc"
    assert launch.main(["run", "-o", str(out), "--quiet", *SMALL]) == 0
    assert out.is_file() and not started and not (tmp_path / "srv").exists()


def test_changed_module_is_found(tmp_path):
    mod = tmp_path / "m.py"
    mod.write_text("x = 1\n")
    files = {str(mod): (mod.stat().st_size, mod.stat().st_mtime_ns)}
    assert server.changed_module(files) == ""
    mod.write_text("x = 22\n")
    assert server.changed_module(files) == str(mod)
    mod.unlink()
    assert server.changed_module(files) == str(mod)


@pytest.mark.parametrize("var, value", [("SPHLAB_SERVER", "sometimes"),
                                        ("SPHLAB_SERVER_IDLE", "-5"),
                                        ("SPHLAB_SERVER_IDLE", "soon")])
def test_bad_server_settings_are_refused_naming_them(tmp_path, var, value):
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(tmp_path / "srv"),
           var: value}
    proc = sphlab_run(env, ["-o", str(tmp_path / "x.nc"), *SMALL])
    assert proc.returncode == 2
    assert f"{var}: got {value!r}" in proc.stderr
    assert not (tmp_path / "x.nc").exists() and not (tmp_path / "srv").exists()


def test_a_server_directory_others_can_open_is_not_used(tmp_path, monkeypatch):
    folder = tmp_path / "srv"
    folder.mkdir(mode=0o755)
    folder.chmod(0o755)
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(folder)}
    monkeypatch.setenv("SPHLAB_SERVER_DIR", str(folder))
    monkeypatch.setenv("SPHLAB_SERVER", "auto")
    monkeypatch.delenv("SLURM_JOB_ID", raising=False)
    with pytest.raises(serving.ServerDirError, match="mode 0700, got .* mode 755"):
        serving.server_dir()
    env.pop("SLURM_JOB_ID", None)
    assert launch.start_server(serving.identity(), env) is False  # refused: not started
    proc = sphlab_run(env, ["-o", str(tmp_path / "x.nc"), *SMALL, "--quiet"])
    assert proc.returncode == 0, proc.stderr  # the run runs in its own process
    time.sleep(1.0)
    assert list(folder.iterdir()) == []  # and no server was started there
    status = subprocess.run([sys.executable, "-m", "sphlab", "server", "status"], env=env,
                            capture_output=True, text=True)
    assert status.returncode == 1 and "mode 0700" in status.stderr


def test_no_server_is_started_in_a_batch_job(monkeypatch, tmp_path):
    monkeypatch.setenv("SPHLAB_SERVER_DIR", str(tmp_path / "srv"))
    env = {**os.environ, "SLURM_JOB_ID": "12345"}
    assert launch.start_server(serving.identity(), env) is False
    assert not (tmp_path / "srv").exists()
    monkeypatch.setenv("SPHLAB_SERVER", "off")
    assert launch.start_server(serving.identity(), dict(os.environ)) is False


def test_a_new_server_stops_those_of_changed_sources(tmp_path):
    folder = tmp_path / "srv"
    folder.mkdir(mode=0o700)
    old = {"pid": 0, "started": 0.0, "python": sys.executable, "key": "0" * 16,
           "host": os.uname().nodename, "package": str(serving.PACKAGE),
           "files": "an older source tree"}
    holder = subprocess.Popen([sys.executable, "-c", f"""
import fcntl, json, os, sys, time
fd = os.open({str(folder / ('0' * 16 + '.lock'))!r}, os.O_RDWR | os.O_CREAT, 0o600)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, json.dumps({{**{old!r}, "pid": os.getpid()}}).encode())
print("held", flush=True)
time.sleep(300)
"""], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(folder)}
    env.pop("SLURM_JOB_ID", None)
    try:
        first = sphlab_run(env, ["-o", str(tmp_path / "x.nc"), *SMALL, "--quiet"])
        assert first.returncode == 0, first.stderr
        assert holder.wait(timeout=120) == -signal.SIGTERM
        # the server writes its log line just after the kill: wait for it, do not race it
        line = f"stopped server {holder.pid}: it serves sources that have changed"
        _until(lambda: line in _logs(folder), f"no {line!r} in the server log")
    finally:
        holder.kill()
        subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                       capture_output=True, timeout=60)


FAKE_SERVER = r"""
import os, signal, socket, sys, threading
from sphlab import launch, serving

sig = int(sys.argv[1])
ident = serving.identity()
folder = serving.server_dir()
listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
listener.bind(str(folder / f"{serving.key_of(ident)}.sock"))
listener.listen(1)
got = []

def fake():  # a server that gets a signal to the client between "go" and "started"
    # blocked here, so that only the client's (main) thread can take them
    signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGHUP, signal.SIGINT, signal.SIGTERM,
                                              signal.SIGCONT, signal.SIGTSTP))
    conn, _ = listener.accept()
    conn.settimeout(10)
    try:
        read = serving.Reader(conn)
        _, fds = read(max_fds=4)
        for fd in fds:
            os.close(fd)
        serving.send_message(conn, {"ready": True})
        assert read()[0] == {"go": True}
        os.kill(os.getpid(), sig)  # before the client has set its handlers
        serving.send_message(conn, {"started": True})
        got.append(read()[0])
        serving.send_message(conn, {"exit": 7})
    finally:
        conn.close()

threading.Thread(target=fake, daemon=True).start()
code = launch.serve(["run"], ident)
print(got, code)
"""


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGINT, signal.SIGTSTP])
def test_a_signal_as_the_run_starts_is_passed_on_not_lost(tmp_path, sig):
    """A signal between "go" (the run may start) and the client's handlers is held, then
    passed on to the run: SIGHUP would have ended the client alone, Ctrl-Z stopped it and
    left the run going (a flaky CI failure)."""
    env = {**os.environ, "SPHLAB_SERVER_DIR": str(tmp_path / "srv")}
    proc = subprocess.run([sys.executable, "-c", FAKE_SERVER, str(int(sig))], env=env,
                          capture_output=True, text=True, timeout=60,
                          start_new_session=True)  # orphaned: SIGTSTP cannot stop it
    relayed = signal.SIGSTOP if sig == signal.SIGTSTP else sig
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("]")[0] == f"[{{'signal': {int(relayed)}}}", proc.stdout
    assert proc.stdout.split()[-1] == "7"


def test_signals_reach_the_run_in_the_order_they_came_even_when_one_interrupts_another():
    """A SIGTERM whose handler ran while the SIGINT's message was being sent overtook it
    (CI: the run saw SIGTERM first and exited 143, not 130) and could split its bytes:
    the relay queues it and sends it after."""
    import json
    import struct

    from sphlab.launch import _Relay

    class Sock:  # a socket during whose first send another signal's handler runs
        def __init__(self):
            self.data, self.nested = b"", True

        def send(self, data):
            if self.nested:
                self.nested = False
                relay(signal.SIGTERM)  # the handler of a signal arriving mid-send
            self.data += data
            return len(data)

        def sendall(self, data):
            self.data += data

    sock = Sock()
    relay = _Relay(sock)
    relay(signal.SIGINT)
    relay(signal.SIGHUP)
    got, data = [], sock.data
    while data:
        (n,) = struct.unpack("!I", data[:4])
        got.append(json.loads(data[4:4 + n])["signal"])
        data = data[4 + n:]
    assert got == [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


LATE_SIGNAL = r"""
import os, signal, sys
from sphlab import launch

class Sock:
    def close(self):
        pass

def read():  # the run's exit, then a batch system's SIGTERM a moment late
    return {"exit": 7}, []

code = launch._wait(Sock(), read, signal.pthread_sigmask(signal.SIG_BLOCK, []))
os.kill(os.getpid(), int(sys.argv[1]))
sys.exit(code)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_just_after_the_run_ended_leaves_the_runs_exit_code(sig):
    """The client reset its signals to their defaults once the run's exit came: a SIGTERM
    in the moment before it exited killed it (-15, CI), as if the run had been
    terminated, although the run had ended with its own code."""
    proc = subprocess.run([sys.executable, "-c", LATE_SIGNAL, str(int(sig))],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 7, (proc.returncode, proc.stderr)


LATE_SIGNAL_OWN = r"""
import os, signal, sys
from sphlab import launch

code = launch.main(["run", "-o", sys.argv[2], "--quiet", "--set", "particles.n_particles=100",
                    "--set", "time.t_end=0.005"])
os.kill(os.getpid(), int(sys.argv[1]))  # as the command exits (or starts a server)
sys.exit(code)
"""


@pytest.mark.parametrize("server", ["off", "auto"])
def test_a_signal_as_a_run_command_exits_leaves_its_exit_code(tmp_path, server):
    """After a run in its own process the handlers were gone while the command started a
    server and exited: a SIGTERM then killed it (-15) although its record was written."""
    env = {**os.environ, "SPHLAB_SERVER": server, "SPHLAB_SERVER_DIR": str(tmp_path / "srv")}
    out = tmp_path / "r.nc"
    proc = subprocess.run([sys.executable, "-c", LATE_SIGNAL_OWN, str(int(signal.SIGTERM)),
                           str(out)], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and out.exists(), (proc.returncode, proc.stderr)
    subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                   capture_output=True, timeout=60)

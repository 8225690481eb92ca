"""A warm server for ``sphlab run``: numba imported and the kernels loaded once, one
forked process per run (see :mod:`sphlab.launch` for what the client sends and when a
server is used).

Start-up (:func:`warm_up`): sphlab's run modules are imported, cached kernels load the
lean way (:func:`sphlab.startup.lean_cache_loads`), and every kernel of
``kernel_signatures.json`` is loaded from numba's cache (or compiled into it, as a first
run would). No kernel is called: the process must stay free of OpenMP threads, since GNU
OpenMP's thread pool does not survive a fork. The server checks that it started no
thread, and refuses to serve otherwise. Only then does it bind its socket (atomically,
by renaming), so a client either finds a warm server or none.

Each connection gets a forked *monitor*, which checks the request (the peer's uid, the
client's :func:`sphlab.serving.identity` against the server's, and that no module the
server imported has changed on disk), says it is ready, and on the client's go forks
the *run*. The run process takes the client's standard streams, working directory,
umask, environment and argv, restarts numba's OpenMP layer for itself, and calls
:func:`sphlab.cli.main`; it gets SIGTERM if its monitor dies. The monitor passes on the
signals the client forwards, sends SIGTERM to the run if the client disappears, and
sends the run's exit status back (negative: ended by that signal).

Files in the server directory, per identity key K: ``K.sock`` (the socket), ``K.lock``
(held by the server for its lifetime; holds its pid, start time and Python), ``K.log``
(start, stop and errors).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import signal
import socket
import struct
import sys
import threading
import time
import traceback
from pathlib import Path

from sphlab import serving

#: the modules a run imports, imported once by the server
RUN_MODULES = ("sphlab.cli", "sphlab.spec", "sphlab.paths", "sphlab.limits",
               "sphlab.checkpoint", "sphlab.load", "sphlab.runner", "sphlab.signals",
               "sphlab.simulation", "sphlab.io", "sphlab.provenance", "sphlab.calibrate",
               "sphlab.precompile")


class Log:
    """Lines with a UTC time stamp, appended to the server's log file."""

    def __init__(self, path: Path):
        self.path = path

    def __call__(self, text: str) -> None:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        try:
            with open(self.path, "a") as f:
                f.write(f"{stamp} [{os.getpid()}] {text}\n")
        except OSError:
            pass


def _threads() -> int:
    """Threads of this process (all of them, not only Python's)."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


def warm_up(log: Log) -> tuple[str, dict[str, str]]:
    """Import what a run imports and load every kernel. Returns ('' when done, else why
    the server must not serve (a thread was started); the environment variables the
    imports set, such as netCDF4's HDF5_PLUGIN_PATH, which a run's own imports would
    set in its environment)."""
    import importlib

    env_before = dict(os.environ)
    import numpy  # noqa: F401  (its BLAS pool starts its threads here; they survive forks)

    baseline = _threads()
    from sphlab.startup import lean_cache_loads

    lean_cache_loads()
    for name in RUN_MODULES:
        importlib.import_module(name)
    try:
        import tqdm  # noqa: F401  (the progress bar on a terminal)
    except ImportError:
        pass
    from sphlab import precompile

    t0 = time.perf_counter()
    outcomes: dict[str, int] = {}
    for entry in precompile.read_signatures():
        if entry["nested"]:
            continue
        kernel, seconds, outcome = precompile.compile_one(entry["kernel"], entry["args"])
        outcomes[outcome.split(":")[0]] = outcomes.get(outcome.split(":")[0], 0) + 1
        if outcome.startswith("skipped"):
            log(f"{kernel}: {outcome}")
    log(f"kernels {outcomes} in {time.perf_counter() - t0:.2f} s")
    added = {k: v for k, v in os.environ.items() if env_before.get(k) != v}
    if _threads() != baseline or threading.active_count() != 1:
        return (f"{_threads() - baseline} thread(s) started while warming up "
                f"({threading.active_count()} Python threads); a fork would not be "
                "safe", added)
    return "", added


def module_files() -> dict[str, tuple[int, int]]:
    """{file: (size, mtime_ns)} of every imported module that has a file."""
    out = {}
    for mod in list(sys.modules.values()):
        path = getattr(mod, "__file__", None)
        if isinstance(path, str) and path not in out:
            try:
                st = os.stat(path)
            except OSError:
                continue
            out[path] = (st.st_size, st.st_mtime_ns)
    return out


def changed_module(files: dict[str, tuple[int, int]]) -> str:
    """The first of ``files`` that changed or went since it was recorded ('' if none)."""
    for path, (size, mtime) in files.items():
        try:
            st = os.stat(path)
        except OSError:
            return path
        if (st.st_size, st.st_mtime_ns) != (size, mtime):
            return path
    return ""


def shadowing_module(cwd_fd: int) -> str:
    """The first module this process imported that the directory ``cwd_fd`` holds a
    module or regular package of the same top-level name ('' if none): a process
    started there, with the directory first on its path, would import that one."""
    import importlib.machinery

    suffixes = (".py", ".pyc", *importlib.machinery.EXTENSION_SUFFIXES)
    tops = {}
    for name, mod in list(sys.modules.items()):
        top = name.partition(".")[0]
        if top not in tops and top not in sys.builtin_module_names and name == top:
            tops[top] = getattr(mod, "__file__", None) is None  # a namespace package
    for top, namespace in sorted(tops.items()):
        candidates = [top + s for s in suffixes] + [f"{top}/__init__.py"]
        if namespace:
            candidates.append(top)
        for entry in candidates:
            try:
                os.stat(entry, dir_fd=cwd_fd)
            except OSError:
                continue
            return entry
    return ""


def _first_difference(a: dict, b: dict) -> str:
    """The first field of two identities that differs (for env: and the variable)."""
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            if k == "env" and isinstance(a.get(k), list) and isinstance(b.get(k), list):
                try:
                    ea, eb = dict(map(tuple, a[k])), dict(map(tuple, b[k]))
                except (TypeError, ValueError):
                    return k
                names = sorted(n for n in set(ea) | set(eb) if ea.get(n) != eb.get(n))
                return f"env: {', '.join(names[:5])}"
            return k
    return ""


class Server:
    def __init__(self, key: str, folder: Path, idle: float):
        self.key = key
        self.folder = folder
        self.idle = idle
        self.sock_path = folder / f"{key}.sock"
        self.log = Log(folder / f"{key}.log")
        self.identity: dict = {}
        self.files: dict = {}
        self.env_added: dict[str, str] = {}
        self.lock_fd = -1
        self.listener: socket.socket | None = None

    # --- life cycle ---------------------------------------------------------------

    def acquire(self) -> bool:
        """Hold the lock of this key (False: another server holds it)."""
        fd = os.open(self.folder / f"{self.key}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "started": time.time(),
                                 "python": sys.executable, "key": self.key,
                                 "package": str(serving.PACKAGE),
                                 "files": serving.key_of({"files": serving.package_files()})
                                 }).encode())
        self.lock_fd = fd
        return True

    def retire_stale(self) -> list[int]:
        """SIGTERM to the servers of this sphlab checkout whose source files differ from
        today's (they can never serve again: no client has their identity), and remove
        the logs of servers gone for over a week. Returns the pids it signalled."""
        mine = json.loads(os.pread(self.lock_fd, 1 << 16, 0))
        stopped = []
        for info in serving.servers():
            if info["key"] == self.key or not isinstance(info.get("pid"), int):
                continue
            if (info.get("package"), info.get("python")) == (mine["package"], mine["python"]) \
                    and info.get("files") != mine["files"]:
                try:
                    os.kill(info["pid"], signal.SIGTERM)
                    stopped.append(info["pid"])
                except OSError:
                    pass
        week = time.time() - 7 * 86400
        for log in self.folder.glob("*.log"):
            try:
                if not (self.folder / f"{log.stem}.lock").exists() and \
                        log.stat().st_mtime < week:
                    log.unlink()
            except OSError:
                pass
        return stopped

    def bind(self) -> None:
        tmp = self.folder / f"{self.key}.{os.getpid()}.tmp"
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(tmp))
        os.chmod(tmp, 0o600)
        sock.listen(64)
        os.replace(tmp, self.sock_path)  # clients see a warm server or none
        self.listener = sock
        self.inode = os.stat(self.sock_path).st_ino

    def close(self) -> None:
        if self.listener is not None:
            try:
                if os.stat(self.sock_path).st_ino == self.inode:
                    os.unlink(self.sock_path)
            except OSError:
                pass
            self.listener.close()
            self.listener = None

    def serve_forever(self) -> str:
        """Accept runs until idle for ``self.idle`` s or stopped; returns why it ended."""
        assert self.listener is not None
        self.listener.settimeout(self.idle)
        while True:
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                return f"idle for {self.idle:g} s"
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    self.listener.close()
                    os.close(self.lock_fd)
                    code = self.monitor(conn)
                except BaseException:
                    self.log("monitor: " + traceback.format_exc().strip())
                finally:
                    os._exit(code)
            conn.close()

    # --- one run -----------------------------------------------------------------

    def refusal(self, conn: socket.socket, request: dict, cwd_fd: int) -> str:
        """Why this server must not run the request ('' if it may)."""
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        _, uid, _ = struct.unpack("3i", creds)
        if uid != os.getuid():
            return f"peer uid {uid} is not the server's {os.getuid()}"
        ident = request.get("identity")
        if not isinstance(ident, dict) or ident != self.identity:
            theirs = ident if isinstance(ident, dict) else {}
            return f"the client's identity differs in {_first_difference(theirs, self.identity)}"
        if not (isinstance(request.get("argv"), list) and isinstance(request.get("env"), dict)
                and isinstance(request.get("umask"), int)):
            return "a malformed request"
        if serving.CWD in self.identity["path"]:
            shadow = shadowing_module(cwd_fd)
            if shadow:
                return (f"the working directory holds {shadow!r}, which a run started "
                        "there would import instead of the server's module")
        changed = changed_module(self.files)
        if changed:
            os.kill(os.getppid(), signal.SIGTERM)  # stale: the server exits
            return f"stale: {changed} changed on disk"
        return ""

    def monitor(self, conn: socket.socket) -> int:
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        conn.settimeout(serving.REPLY_TIMEOUT)
        request, fds = serving.recv_message(conn, max_fds=4)
        try:
            why = self.refusal(conn, request, fds[3]) if len(fds) == 4 else "no descriptors"
            if why:
                self.log(f"refused a run: {why}")
                serving.send_message(conn, {"ready": False, "why": why})
                return 0
            serving.send_message(conn, {"ready": True})
            try:
                go, _ = serving.recv_message(conn)
            except (OSError, ConnectionError):
                go = {}
            if go.get("go") is not True:
                self.log("a client left before its run started (it runs in its own process)")
                return 0
            t0 = time.perf_counter()
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    code = run_child(conn, fds, request, self.env_added)
                finally:
                    os._exit(code)
        finally:
            for fd in fds:
                os.close(fd)
        conn.settimeout(None)

        def relay():  # signals from the client; its end means SIGTERM
            try:
                while True:
                    msg, _ = serving.recv_message(conn)
                    sig = msg.get("signal")
                    if sig in [int(s) for s in serving.HANDLED]:
                        os.kill(pid, sig)
            except (OSError, ValueError, ConnectionError):
                try:
                    os.kill(pid, signal.SIGTERM)
                except OSError:
                    pass

        threading.Thread(target=relay, daemon=True).start()
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        try:
            serving.send_message(conn, {"exit": code})
        except OSError:
            pass
        self.log(f"run {pid}: exit {code} after {time.perf_counter() - t0:.2f} s: "
                 + " ".join(map(str, request["argv"][1:]))[:300])
        return 0


def _set_parent_death_signal() -> None:
    """SIGTERM to this process when its parent (the monitor) dies (Linux)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _restart_openmp() -> None:
    """Make numba's OpenMP layer this process's own. It records the pid that launched
    it and refuses parallel regions in that pid's children (GNU OpenMP is not
    fork-safe once its threads exist; the server never started them). Launching again
    records this pid; the layer's other state is set once and kept."""
    from numba.np.ufunc import parallel

    if getattr(parallel, "_is_initialized", False) and \
            getattr(parallel, "_threading_layer", "") == "omp":
        import ctypes

        from numba.np.ufunc import omppool

        ctypes.CFUNCTYPE(None, ctypes.c_int)(omppool.launch_threads)(parallel.NUM_THREADS)


def run_child(conn: socket.socket, fds: list[int], request: dict,
              env_added: dict[str, str]) -> int:
    """The run process: become the client's command and call :func:`sphlab.cli.main`.
    Its environment is the client's, with what the server's imports set (``env_added``)
    as the same imports in the client's process would have."""
    import io

    _set_parent_death_signal()
    conn.close()
    for target, fd in zip((0, 1, 2), fds[:3], strict=True):
        os.dup2(fd, target)
    os.fchdir(fds[3])
    for fd in fds:
        if fd > 2:
            os.close(fd)
    ident_path = request["identity"]["path"]
    if serving.CWD in ident_path:  # as the client's: modules not yet imported are found there
        sys.path.insert(ident_path.index(serving.CWD), os.getcwd())
    os.umask(request["umask"])
    os.environ.clear()
    os.environ.update({str(k): str(v) for k, v in request["env"].items()})
    os.environ.update(env_added)
    sys.argv = [str(a) for a in request["argv"]]
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as Python starts
    enc = sys.stdout.encoding if sys.stdout is not None else "utf-8"
    sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False), encoding=enc)
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), encoding=enc,
                                  line_buffering=os.isatty(1))
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), encoding=enc,
                                  errors="backslashreplace", line_buffering=True)
    _restart_openmp()
    from sphlab.cli import main as cli_main

    try:
        code = cli_main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
    except BaseException:
        traceback.print_exc()
        code = 1
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except OSError:
            pass
    return code


def main(argv: list[str], path: list[str]) -> int:
    """The server, started by :func:`sphlab.launch.start_server` with ``--key K --dir D`` and
    the client's search path (``sys.path`` is set to it, less :data:`serving.CWD`)."""
    ap = argparse.ArgumentParser(prog="sphlab.server")
    ap.add_argument("--key", required=True)
    ap.add_argument("--dir", required=True)
    args = ap.parse_args(argv)
    folder = Path(args.dir)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    server = Server(args.key, folder, serving.idle_seconds())
    if not server.acquire():
        return 0  # a server of this key runs already
    log = server.log
    try:
        server.identity = {**serving.identity(), "path": path}
        if serving.key_of(server.identity) != args.key:
            log("not started: this process's identity is not the one it was started for")
            return 1
        t0 = time.perf_counter()
        why, server.env_added = warm_up(log)
        if why:
            log(f"not serving: {why}")
            return 1
        server.files = module_files()
        for pid in server.retire_stale():
            log(f"stopped server {pid}: it serves sources that have changed since")

        def stop(signum, frame):
            raise SystemExit(0)

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # monitors are reaped at once
        server.bind()
        log(f"serving {server.sock_path} (warm in {time.perf_counter() - t0:.2f} s, "
            f"{len(server.files)} module files, idle limit {server.idle:g} s)")
        try:
            why = server.serve_forever()
        except SystemExit:
            why = "stopped (SIGTERM)"
        log(f"exiting: {why}")
        return 0
    except Exception:
        log("failed: " + traceback.format_exc().strip())
        return 1
    finally:
        server.close()


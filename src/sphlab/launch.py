"""The ``sphlab`` command: ``sphlab run`` handed to a warm server when one is running.

Importing numba and loading sphlab's cached kernels costs a fresh process about
1.2-1.5 s, whatever the run. A warm server (:mod:`sphlab.server`) has paid that once;
for each run it forks a process that calls :func:`sphlab.cli.main` with this command's
arguments, environment, working directory, umask and standard streams (passed as file
descriptors), so the run, its messages, its files and its exit code are those of the
same command run in this process. The forked process runs the same machine code, so
records are bit-identical either way.

This module imports only the standard library, and ``sphlab run`` imports nothing else
when a server takes the run. Otherwise (no server, ``SPHLAB_SERVER=off``, or a server
that refuses the run) the command runs in this process, as before; with
``SPHLAB_SERVER=auto`` (the default) it then starts a server in the background for the
runs that follow, except inside a batch job (SLURM, PBS, LSF, SGE), where no later run
shares the allocation.

A server serves only commands whose process would have been the same as its own: the
same Python and interpreter options, ``sys.path`` (see
:func:`sphlab.serving.search_path`), sphlab source files (names, sizes, modification
times), environment (apart from :data:`sphlab.serving.VOLATILE`), user, groups, host,
cgroup, CPU affinity, niceness and resource limits (:func:`sphlab.serving.identity`).
Its socket's name is a hash of that; the server compares the whole identity again, and
refuses a run if any module it has imported has changed on disk
since (then it exits). A new server stops the servers of the same checkout whose
sources have changed since they started (no client can reach them any more).

Signals SIGINT, SIGTERM and SIGHUP to this command are passed on to the run, SIGTSTP
(Ctrl-Z) stops the run and then this command, SIGCONT continues both; if this command
dies, the run gets SIGTERM. The client checks that the socket's server is of its own
user before it sends anything.

A server exits after ``SPHLAB_SERVER_IDLE`` seconds (default 600) without a request;
``sphlab server status`` lists the servers, ``sphlab server stop`` ends them. Servers
are used on Linux only (they need ``fork`` and the socket's peer credentials).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sys

from sphlab.serving import (
    BATCH_JOB_VARIABLES,
    CWD,
    FAILED_RETRY,
    HANDLED,
    REPLY_TIMEOUT,
    Reader,
    identity,
    idle_seconds,
    key_of,
    mode,
    peer_uid,
    send_message,
    server_dir,
)

# --- the client -----------------------------------------------------------------------

RELAYED_HERE = (*HANDLED, signal.SIGCONT, signal.SIGTSTP)  # what _wait passes on

def _stream_fds() -> list[int]:
    """Descriptors 0, 1, 2 (each replaced by /dev/null if closed) and the working
    directory (O_PATH: it needs no read permission)."""
    fds = []
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
            fds.append(fd)
        except OSError:
            fds.append(os.open(os.devnull, os.O_RDWR))
    flags = getattr(os, "O_PATH", os.O_RDONLY) | getattr(os, "O_DIRECTORY", 0)
    fds.append(os.open(".", flags))
    return fds


def serve(argv: list[str], ident: dict) -> int | None:
    """Run ``sphlab <argv>`` in the warm server of this process's identity ``ident``;
    its exit code, or None when no server took it (nothing of the run has happened
    then)."""
    try:
        path = server_dir(create=False) / f"{key_of(ident)}.sock"
    except (OSError, ValueError):
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    fds: list[int] = []
    try:
        sock.settimeout(REPLY_TIMEOUT)
        sock.connect(str(path))
        if peer_uid(sock) != os.getuid():
            raise ConnectionError("the socket's server is another user's")
        fds = _stream_fds()
        send_message(sock, {"identity": ident, "argv": sys.argv[:1] + list(argv),
                            "env": dict(os.environ), "umask": _umask()}, fds)
        read = Reader(sock)
        reply, _ = read()
        if not isinstance(reply, dict) or reply.get("ready") is not True:
            return None  # refused (a stale server, another identity): run here
        # From "go" the run may start; a signal that came before _wait's handlers would
        # reach this process alone (Ctrl-Z would stop it and leave the run going). It is
        # held until they are set, then passed on (or, run here, acts as it would).
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, RELAYED_HERE)
        try:
            send_message(sock, {"go": True})
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            raise
    except (OSError, ValueError, ConnectionError):
        sock.close()
        return None
    finally:
        for fd in fds[3:]:
            os.close(fd)
    try:  # after "go" the run may have started: only an explicit "not started" falls back
        sock.settimeout(None)
        started, _ = read()
    except (OSError, ValueError, ConnectionError) as exc:
        sock.close()
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        print(f"sphlab: the sphlab server did not say whether it started the run ({exc}); "
              "see `sphlab server status`", file=sys.stderr)
        return 1
    if not isinstance(started, dict) or started.get("started") is not True:
        sock.close()
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        return None  # the server could not start it (e.g. fork failed): run here
    return _wait(sock, read, mask)


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass


def _ignore_late_signals() -> None:
    """Once the run is over and its exit code known, SIGINT, SIGTERM and SIGHUP (a batch
    system's SIGTERM a moment late) are ignored until this process exits with that code:
    at their defaults they would kill it, its run's code unsaid."""
    for sig in HANDLED:
        signal.signal(sig, signal.SIG_IGN)


def _wait(sock: socket.socket, read: Reader, mask: set) -> int:
    """Pass signals on to the run until it ends; its exit code. Ctrl-Z stops the run
    and then this process; fg continues both. A run ended by a signal ends this process
    by the same signal. The signals held since "go" are unblocked (to ``mask``, the
    signal mask before) once the handlers are set, and so passed on."""

    forward = _Relay(sock)

    def stop(signum, frame):  # SIGTSTP: stop the run, then this process
        forward(signal.SIGSTOP, frame)
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTSTP)  # the kernel drops it in an orphaned group
        signal.signal(signal.SIGTSTP, stop)
        forward(signal.SIGCONT, frame)  # continued, or never stopped: so is the run

    for sig in HANDLED:
        signal.signal(sig, forward)
    signal.signal(signal.SIGCONT, forward)
    signal.signal(signal.SIGTSTP, stop)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    try:
        while True:
            msg, _ = read()
            if isinstance(msg, dict) and "exit" in msg:
                code = int(msg["exit"])
                break
    except (OSError, ValueError, ConnectionError) as exc:
        print(f"sphlab: the sphlab server's process for this run ended without its exit "
              f"status ({exc}); see `sphlab server status`", file=sys.stderr)
        return 1
    finally:
        sock.close()
        _ignore_late_signals()
        for sig in (signal.SIGCONT, signal.SIGTSTP):
            signal.signal(sig, signal.SIG_DFL)
    if code < 0:  # ended by signal -code: end the same way, as a process of its own would
        _flush()
        if -code not in (signal.SIGKILL, signal.SIGSTOP):  # (these have no handler)
            signal.signal(-code, signal.SIG_DFL)
        os.kill(os.getpid(), -code)
        return 128 - code
    return code


class _Relay:
    """The client's signal handler: each signal to the run as one message, in the order
    the signals came. A signal whose handler runs while another's message is being sent
    (Python runs a handler between any two bytecodes, inside the first handler too) is
    queued and sent after it: sent at once it overtook the first (a SIGINT then SIGTERM
    reached the run as SIGTERM first) and could split its bytes."""

    def __init__(self, sock: socket.socket):
        self.sock, self.pending, self.sending = sock, [], False

    def __call__(self, signum, frame=None) -> None:
        self.pending.append(int(signum))
        while self.pending and not self.sending:
            self.sending = True
            try:
                while self.pending:
                    sig = self.pending.pop(0)
                    try:
                        send_message(self.sock, {"signal": sig})
                    except OSError:
                        pass
            finally:
                self.sending = False  # one queued in the instant before: the loop sends it


def start_server(ident: dict, env: dict) -> bool:
    """Start a server for the identity ``ident`` of this process as it started, with its
    environment ``env`` of then (a run's imports add variables), in the background; it
    exits at once if one is already running. Not after a server of this identity failed
    to start in the last hour (its ``.failed`` file says why). Returns whether one was
    started."""
    if mode() != "auto" or any(env.get(v) for v in BATCH_JOB_VARIABLES):
        return False
    import subprocess
    import time

    key = key_of(ident)
    try:
        folder = server_dir(create=True).resolve()
        if time.time() - os.stat(folder / f"{key}.failed").st_mtime < FAILED_RETRY:
            return False
    except FileNotFoundError:
        pass
    except (OSError, ValueError):
        return False
    try:  # the interpreter's own options (-E, -X ..., -W ...), as multiprocessing passes them
        flags = subprocess._args_from_interpreter_flags()
    except AttributeError:
        flags = []
    if ident.get("unbuffered") and "-u" not in flags:
        flags.append("-u")
    boot = ("import json, sys; path = json.loads(sys.argv[1]); sys.path[:] = [p for p in "
            f"path if p != {CWD!r}]; from sphlab.server import main; "
            "sys.exit(main(sys.argv[2:], path))")
    try:
        subprocess.Popen([sys.executable, *flags, "-c", boot, json.dumps(ident["path"]),
                          "--key", key, "--dir", str(folder)],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, cwd="/", start_new_session=True,
                         close_fds=True, env=env)
    except OSError:
        return False
    return True


def command() -> None:
    """The ``sphlab`` console command: :func:`main`, then exit with its code. A run made
    in this process ends without the interpreter's teardown (freeing every module and
    numba's and LLVM's objects: 70-120 ms after a dam break of 2,000 particles, a tenth
    of the command), when nothing is left that teardown would finish
    (:func:`_exit_without_teardown`), and only when this is the program: called from
    the console script or ``python -m sphlab``, not from a debugger, profiler or other
    runner that acts after the program returns (``python -m pdb``, ``-m cProfile -o``)."""
    argv = sys.argv[1:]
    code = main(argv)
    if argv[:1] == ["run"] and "sphlab.cli" in sys.modules and _is_the_program(
            sys._getframe(1)):  # run here, not served
        _exit_without_teardown(code)
    sys.exit(code)


def _is_the_program(caller) -> bool:
    """Whether ``caller`` (the frame that called :func:`command`) is a module's top level
    with nothing above it but runpy (``python -m``)."""
    if caller.f_code.co_name != "<module>":
        return False
    frame = caller.f_back
    while frame is not None:
        if frame.f_globals.get("__name__") != "runpy":
            return False
        frame = frame.f_back
    return True


def _writable_files_open() -> list[str]:
    """Regular files this process has open for writing, other than its standard streams
    (Linux; elsewhere a placeholder entry: the normal exit)."""
    if not sys.platform.startswith("linux"):
        return ["(not Linux)"]
    import fcntl
    import stat

    standard = set()
    for stream in (sys.stdin, sys.stdout, sys.stderr):
        try:
            standard.add(stream.fileno())
        except (AttributeError, OSError, ValueError):
            pass
    found = []
    try:
        fds = [int(fd) for fd in os.listdir("/proc/self/fd")]
    except OSError:
        return ["(no /proc/self/fd)"]
    for fd in fds:
        if fd in standard:
            continue
        try:
            mode, flags = os.fstat(fd).st_mode, fcntl.fcntl(fd, fcntl.F_GETFL)
        except OSError:
            continue  # the listing's own descriptor, closed since
        if stat.S_ISREG(mode) and flags & (os.O_WRONLY | os.O_RDWR):
            try:
                found.append(os.readlink(f"/proc/self/fd/{fd}"))
            except OSError:
                found.append(f"descriptor {fd}")
    return found


def _watched() -> bool:
    """Whether something would act at or after the normal exit: a tracer or profiler
    (a debugger, coverage, cProfile; on Python 3.12+ also through sys.monitoring), the
    interactive prompt that ``-i`` or PYTHONINSPECT opens after the program, or
    development mode (its ResourceWarnings come at teardown)."""
    if sys.gettrace() is not None or sys.getprofile() is not None:
        return True
    if sys.flags.inspect or os.environ.get("PYTHONINSPECT") or sys.flags.dev_mode:
        return True
    monitoring = getattr(sys, "monitoring", None)
    return monitoring is not None and any(monitoring.get_tool(i) is not None
                                          for i in range(6))


def _exit_without_teardown(code: int) -> None:
    """End the process with ``code`` at once (``os._exit``), after what Python's own exit
    does that matters here: the atexit callbacks, a flush of stdout and stderr (a failed
    one is reported and makes the code 120, as there) and of the C library's streams.
    Returns instead, for the normal exit, when ``code`` is not an int, while something
    watches (:func:`_watched`), a thread that is not a daemon runs (Python would wait for
    it), or a regular file is open for writing (its buffers and the libraries' exit
    handlers, HDF5's, would be skipped)."""
    import atexit
    import threading

    if not isinstance(code, int) or _watched():
        return
    if any(t.is_alive() and not t.daemon and t is not threading.main_thread()
           for t in threading.enumerate()) or _writable_files_open():
        return
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        if stream is None or getattr(stream, "closed", False):
            continue  # Python's exit skips them too
        try:
            stream.flush()
        except (OSError, ValueError) as exc:
            code = 120
            if stream is sys.stdout:
                try:
                    print(f"Exception ignored in: {stream!r}\n{type(exc).__name__}: {exc}",
                          file=sys.stderr, flush=True)
                except (OSError, ValueError):
                    pass
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)  # C's stdout and the like (printf of a library)
    except (OSError, AttributeError):
        pass
    os._exit(code)


def main(argv: list[str] | None = None) -> int:
    """The ``sphlab`` command's work: its exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    is_run = argv[:1] == ["run"] and sys.platform.startswith("linux")  # fork, SO_PEERCRED
    try:
        serving = is_run and mode() != "off"
        if serving:
            idle_seconds()  # checked here, for the server this run may start
    except ValueError as exc:
        print(f"sphlab: {exc}", file=sys.stderr)
        return 2
    if serving:
        env = dict(os.environ)
        try:
            ident = identity()
        except OSError:
            serving = False
    if serving:
        code = serve(argv, ident)
        if code is not None:
            return code
    from sphlab.cli import main as cli_main

    code = cli_main(argv)
    if is_run:
        _ignore_late_signals()
    if serving:
        _flush()
        start_server(ident, env)
    return code

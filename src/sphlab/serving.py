"""What the ``sphlab run`` client (:mod:`sphlab.launch`) and the warm server
(:mod:`sphlab.server`) share: the settings, the server directory, the identity of a
process that decides which server may run its command, the messages on the socket, and
the list of running servers (``sphlab server status|stop``). Standard library only
(and :mod:`sphlab.signals`, which is too)."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import sys
from pathlib import Path

from sphlab.signals import HANDLED

PROTOCOL = 1
PACKAGE = Path(__file__).resolve().parent
#: environment variables that differ between shells, or steer only the client and its
#: choice of server, without changing a run (SPHLAB_RERUN_COMMAND: the study's command
#: line, which the workflow sets for its report job; one server serves every study); a
#: served run still gets them, from its client's environment
VOLATILE = frozenset({"PWD", "OLDPWD", "SHLVL", "_", "SPHLAB_SERVER", "SPHLAB_SERVER_DIR",
                      "SPHLAB_SERVER_IDLE", "SPHLAB_RERUN_COMMAND"})
#: the batch systems in whose jobs no server is started
BATCH_JOB_VARIABLES = ("SLURM_JOB_ID", "PBS_JOBID", "LSB_JOBID", "JOB_ID")
#: what a client may ask its run's monitor to send to the run (SIGSTOP/SIGCONT: Ctrl-Z, fg)
RELAYED = (*HANDLED, signal.SIGSTOP, signal.SIGCONT)
MODES = ("auto", "off")
DEFAULT_IDLE = 600.0
REPLY_TIMEOUT = 10.0  # s: the server checks a request in milliseconds
FAILED_RETRY = 3600.0  # s: no new server of an identity whose server failed to start


class ServerDirError(OSError):
    """The server directory is missing and cannot be made, or is not this user's alone."""


def mode() -> str:
    """SPHLAB_SERVER: 'auto' (the default: use a running server, else start one after the
    run) or 'off'. Raises ValueError naming the variable for anything else."""
    raw = os.environ.get("SPHLAB_SERVER", "auto")
    value = raw.strip().lower() or "auto"
    if value not in MODES:
        raise ValueError(f"SPHLAB_SERVER: got {raw!r}; expected one of {', '.join(MODES)}")
    return value


def idle_seconds() -> float:
    """SPHLAB_SERVER_IDLE: seconds a server waits for a run before it exits (> 0)."""
    text = os.environ.get("SPHLAB_SERVER_IDLE", "")
    if not text.strip():
        return DEFAULT_IDLE
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < 1e9):
        raise ValueError(f"SPHLAB_SERVER_IDLE: got {text!r}; expected seconds > 0")
    return value


def server_dir_path() -> Path:
    """Where the servers' sockets are (see :func:`server_dir`), not checked."""
    explicit = os.environ.get("SPHLAB_SERVER_DIR")
    if explicit:
        return Path(explicit)
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "sphlab"
    return Path("/tmp") / f"sphlab-{os.getuid()}"


def server_dir(create: bool = True) -> Path:
    """SPHLAB_SERVER_DIR, else $XDG_RUNTIME_DIR/sphlab, else /tmp/sphlab-<uid>: made with
    mode 0700; refused (ServerDirError) unless it is a directory of this user that no
    one else can read or write."""
    path = server_dir_path()
    if create:
        try:
            path.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise ServerDirError(f"server directory {str(path)!r}: {exc.strerror}") from None
    try:
        st = os.lstat(path)
    except OSError as exc:
        raise ServerDirError(f"server directory {str(path)!r}: {exc.strerror}") from None
    import stat

    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise ServerDirError(f"server directory {str(path)!r}: expected a directory owned "
                             f"by uid {os.getuid()} with mode 0700, got uid {st.st_uid} "
                             f"mode {stat.S_IMODE(st.st_mode):o}")
    return path


def package_files() -> list:
    """[relative path, size, mtime_ns] of sphlab's source and data files."""
    out = []
    for root, dirs, files in os.walk(PACKAGE):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith((".py", ".json", ".yaml")):
                st = os.stat(os.path.join(root, name))
                out.append([os.path.relpath(os.path.join(root, name), PACKAGE), st.st_size,
                            st.st_mtime_ns])
    return out


def _read_or_raise(path: str) -> str:
    """The text of a /proc file the identity needs; OSError if it cannot be read (two
    processes that cannot read it would look alike: then there is no server)."""
    with open(path) as f:
        return f.read()


_STATUS_FIELDS = ("NoNewPrivs", "Seccomp", "CapEff", "CapBnd")


def _confinement() -> list:
    """The namespaces (mount, pid, user, ...) this process lives in and its privilege
    limits: a process in a sandbox must not hand its run to one outside it. Raises
    OSError when they cannot be read (a sandbox that hides /proc/self/ns or
    /proc/self/status; see :func:`_read_or_raise`)."""
    names = sorted(os.listdir("/proc/self/ns"))
    if not names:
        raise OSError("/proc/self/ns lists no namespace")
    ns = [[name, os.readlink(f"/proc/self/ns/{name}")] for name in names]
    status = [line for line in _read_or_raise("/proc/self/status").splitlines()
              if line.split(":")[0] in _STATUS_FIELDS]
    return [ns, status]


def _unbuffered() -> bool:
    """Whether this Python writes its standard streams through (``-u`` or
    PYTHONUNBUFFERED), seen on the first of stdout and stderr that is open."""
    for stream in (sys.__stdout__, sys.__stderr__):
        if stream is not None:
            return bool(getattr(stream, "write_through", False))
    return bool(os.environ.get("PYTHONUNBUFFERED"))


def identity() -> dict:
    """Everything that makes this process's run the same as a server's forked one.
    Raises OSError when part of it cannot be read (see :func:`_confinement`); the
    command then runs in its own process and starts no server."""
    import resource

    limits = {name: resource.getrlimit(getattr(resource, name))
              for name in sorted(dir(resource)) if name.startswith("RLIMIT_")}
    return json.loads(json.dumps({  # as JSON carries it (tuples become lists)
        "protocol": PROTOCOL,
        "executable": sys.executable,
        "python": sys.version,
        "flags": repr(sys.flags),
        "xoptions": repr(sorted(sys._xoptions.items())),
        "warnoptions": list(sys.warnoptions),
        "unbuffered": _unbuffered(),
        "path": search_path(),
        "package": str(PACKAGE),
        "files": package_files(),
        "env": sorted((k, v) for k, v in os.environ.items() if k not in VOLATILE),
        "host": os.uname().nodename,
        "uid": os.getuid(),
        "gid": os.getgid(),
        "groups": sorted(os.getgroups()),
        "cgroup": _read_or_raise("/proc/self/cgroup"),
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
        else [],
        "nice": os.getpriority(os.PRIO_PROCESS, 0),
        "rlimits": [[k, list(v)] for k, v in limits.items()],
        "confinement": _confinement(),
    }))


CWD = "<cwd>"


def search_path() -> list[str]:
    """``sys.path`` with absolute entries; its first entry, when it is the working
    directory (``python -m``, ``-c``), as :data:`CWD`: a server serves clients in any
    directory, and checks that the directory holds none of the modules it has imported
    (which a run of the client's own would import from there)."""
    cwd = os.getcwd()
    out = [os.path.abspath(p) if p else cwd for p in sys.path]
    if out and (not sys.path[0] or out[0] == cwd):
        out[0] = CWD
    return out


def key_of(ident: dict) -> str:
    """The name of the server of this identity (16 hex digits of its SHA-256)."""
    import hashlib

    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def peer_uid(sock: socket.socket) -> int:
    """The uid of the process at the other end of a Unix socket (SO_PEERCRED)."""
    creds = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    return struct.unpack("3i", creds)[1]


# --- messages: a 4-byte length, then JSON ----------------------------------------------

def send_message(sock: socket.socket, obj, fds: list[int] | None = None) -> None:
    data = json.dumps(obj).encode()
    data = struct.pack("!I", len(data)) + data
    sent = socket.send_fds(sock, [data], fds) if fds else sock.send(data)
    if sent < len(data):
        sock.sendall(data[sent:])


class Reader:
    """The messages of one connection, in order: bytes that arrive with one message and
    belong to the next are kept for it."""

    def __init__(self, sock: socket.socket, limit: int = 1 << 24):
        self.sock = sock
        self.limit = limit
        self.buf = b""

    def _need(self) -> int:
        if len(self.buf) < 4:
            return 4
        n = struct.unpack("!I", self.buf[:4])[0]
        if n > self.limit:
            raise ConnectionError(f"message of {n} bytes (at most {self.limit})")
        return 4 + n

    def __call__(self, max_fds: int = 0):
        """(object, [fds]) of the next message; ConnectionError when the peer is gone.
        With ``max_fds``, descriptors that come with it (at most that many)."""
        fds: list[int] = []
        try:
            while len(self.buf) < self._need():
                if max_fds and not fds:
                    chunk, got, _, _ = socket.recv_fds(self.sock, 1 << 16, max_fds)
                    fds.extend(got)
                else:
                    chunk = self.sock.recv(1 << 16)
                if not chunk:
                    raise ConnectionError("connection closed")
                self.buf += chunk
            n = self._need()
            data, self.buf = self.buf[4:n], self.buf[n:]
            return json.loads(data), fds
        except BaseException:
            for fd in fds:
                os.close(fd)
            raise


# --- sphlab server status | stop -------------------------------------------------------

def servers() -> list[dict]:
    """The servers of this host in the server directory, from the lock files they hold:
    [{key, pid, started, python, host, package, files, serving, log}] (``files``: a
    digest of the sphlab sources it serves; ``serving``: its socket is bound). A lock
    that no process holds is a leftover of a server that was killed; it is left alone
    (a server removes its own at exit)."""
    try:
        folder = server_dir(create=False)
    except ServerDirError:
        return []
    import fcntl
    import time

    out = []
    for lock in sorted(folder.glob("*.lock")):
        key = lock.stem
        try:
            fd = os.open(lock, os.O_RDONLY)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                continue  # not held: a leftover
            except OSError:  # held: a server lives
                pass
            for _ in range(10):  # a server that just took its lock writes it next
                info = json.loads(os.pread(fd, 1 << 16, 0) or b"{}")
                if info:
                    break
                time.sleep(0.02)
            if info.get("host") != os.uname().nodename:
                continue  # a server of another host sharing this directory
            out.append({"key": key, "pid": info.get("pid"), "started": info.get("started"),
                        "python": info.get("python"), "host": info.get("host"),
                        "package": info.get("package"), "files": info.get("files"),
                        "serving": (folder / f"{key}.sock").exists(),
                        "log": str(folder / f"{key}.log")})
        except ValueError:
            continue
        finally:
            os.close(fd)
    return out


def stop_servers(timeout: float = 5.0) -> list[dict]:
    """SIGTERM to every server (its runs go on); returns those it stopped, after waiting
    up to ``timeout`` s for them to exit."""
    import time

    found = servers()
    for info in found:
        if isinstance(info["pid"], int) and info["pid"] > 0:
            try:
                os.kill(info["pid"], signal.SIGTERM)
            except OSError:
                pass
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = {s["key"] for s in servers()}
        if not alive & {s["key"] for s in found}:
            break
        time.sleep(0.05)
    return found



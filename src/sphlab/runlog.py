"""A run's messages appended to a log that outlives its job (``sphlab run --append-log``).

Snakemake empties a job's declared log before each attempt, so a run split over attempts
(a time cap, a retry after a kill) would keep only its last attempt's messages. With
``--append-log FILE`` everything the command prints to stdout and stderr also goes to
FILE, opened for appending: a header line (UTC time, host, pid, the batch job's id, the
command), the messages, and an exit line (time, seconds, exit code and what it means).
The file is never emptied: each invocation adds its part.

- A traceback that leaves the command goes to FILE before the interpreter prints it,
  and the exit line then names the exception.
- A run stopped at once by a repeated signal leaves its message there but no exit line
  (:meth:`sphlab.signals.StopFlag.also_tell`, given the :class:`AppendedLog`); one
  ended by SIGKILL or a lost node leaves neither.
- If writing FILE fails (a full disk, a quota), the log stops there with one warning on
  stderr; the run goes on.
- Not in FILE: what a library writes to descriptor 2 itself (an HDF5 error stack), the
  refusals of ``-o`` and ``--append-log`` (they come before the log is opened), and a
  progress bar on a terminal (drawn there only).

Only the standard library is imported: ``sphlab run`` opens the log before numba loads.
"""

from __future__ import annotations

import io
import os
import socket
import sys
import time
import traceback
from pathlib import Path

#: the batch systems' job id variables, named in the header when set
JOB_ID_VARIABLES = ("SLURM_JOB_ID", "PBS_JOBID", "LSB_JOBID", "JOB_ID")


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class _LogFile:
    """The appended file; a write that fails closes it and warns once on ``warn_to``,
    and every later write is dropped (the run must not fail for its log)."""

    def __init__(self, path: Path, warn_to):
        self.path = path
        self.warn_to = warn_to
        self.handle = open(path, "a", buffering=1, encoding="utf-8",  # noqa: SIM115
                           errors="backslashreplace")

    def write(self, text: str) -> None:
        if self.handle is None:
            return
        try:
            self.handle.write(text)
        except (OSError, ValueError, RuntimeError) as exc:  # Runtime: a signal mid-write
            self._fail(exc)

    def flush(self) -> None:
        if self.handle is None:
            return
        try:
            self.handle.flush()
        except (OSError, ValueError, RuntimeError) as exc:
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        """Close the file and say once why the rest is not appended."""
        self.close()
        try:
            self.warn_to.write(f"\nsphlab: --append-log: writing {str(self.path)!r} "
                               f"failed ({getattr(exc, 'strerror', None) or exc}); "
                               "the rest is not appended\n")
        except (OSError, ValueError):
            pass

    def fileno(self) -> int:
        return self.handle.fileno() if self.handle is not None else -1

    def close(self) -> None:
        handle, self.handle = self.handle, None
        if handle is not None:
            try:
                handle.close()
            except (OSError, ValueError):
                pass


class _Tee(io.TextIOBase):
    """A text stream writing to ``stream`` and to the log file ``log``."""

    def __init__(self, stream, log: _LogFile):
        self.stream = stream
        self.log = log

    def write(self, text: str) -> int:
        n = self.stream.write(text)
        self.log.write(text)
        return n

    def flush(self) -> None:
        self.stream.flush()
        self.log.flush()

    def isatty(self) -> bool:
        return self.stream.isatty()

    def fileno(self) -> int:
        return self.stream.fileno()

    @property
    def encoding(self):
        return getattr(self.stream, "encoding", "utf-8")

    def writable(self) -> bool:
        return True


def _remove(path: Path | None, dirs: list[Path]) -> None:
    """Remove ``path`` (if not None), then the directories ``dirs`` (deepest first) where
    empty; errors are ignored."""
    for target in ([path] if path is not None else []) + dirs:
        try:
            if target == path:
                target.unlink()
            else:
                target.rmdir()
        except OSError:
            pass


def terminal(stream):
    """The stream under a tee of :class:`AppendedLog` (itself if it is none): where a
    progress bar is drawn, so that its frames stay out of the log."""
    return stream.stream if isinstance(stream, _Tee) else stream


class AppendedLog:
    """While open (:meth:`open`, then a ``with`` block that closes it), sys.stdout and
    sys.stderr also write to ``path``, appended line by line; :meth:`finish` writes the
    exit line."""

    def __init__(self, path: str | os.PathLike, command: str):
        self.path = Path(path)
        self.command = command
        self.log: _LogFile | None = None
        self._streams = None
        self._started = 0.0

    def open(self) -> None:
        """Open the file (its directories made) and write the header, then install the
        tees; OSError if the file cannot be opened or written (then nothing is
        installed, and a file or directories made for it are removed again)."""
        made = [d for d in (self.path.parent, *self.path.parent.parents) if not d.exists()]
        existed = self.path.exists()
        job = next((f", {v} {os.environ[v]}" for v in JOB_ID_VARIABLES if os.environ.get(v)),
                   "")
        log = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            log = _LogFile(self.path, sys.stderr)
            log.handle.write(f"== {_utc()} started on {socket.gethostname()} "
                             f"(pid {os.getpid()}{job}): {self.command}\n")
            log.handle.flush()
        except (OSError, ValueError):
            if log is not None:
                log.close()
            _remove(None if existed else self.path, made)
            raise
        self.log = log
        self._started = time.monotonic()
        self._streams = (sys.stdout, sys.stderr)
        sys.stdout, sys.stderr = _Tee(sys.stdout, log), _Tee(sys.stderr, log)

    def fileno(self) -> int:
        """The log file's descriptor (-1 before it is open and once it is closed)."""
        return self.log.fileno() if self.log is not None else -1

    def __enter__(self) -> AppendedLog:
        if self.log is None:
            self.open()
        return self

    def finish(self, code: int, meaning: str) -> None:
        """The exit line: time, seconds since the header, ``code`` and its ``meaning``."""
        self.log.write(f"== {_utc()} ended after {time.monotonic() - self._started:.1f} s: "
                       f"exit {code} ({meaning})\n")

    def __exit__(self, exc_type, exc, tb) -> None:
        sys.stdout, sys.stderr = self._streams
        try:
            if isinstance(exc, Exception):
                self.log.write("".join(traceback.format_exception(exc_type, exc, tb)))
            if exc is not None:  # an error, or a stop raised through the command
                self.log.write(f"== {_utc()} ended by {exc_type.__name__}: {exc}\n")
        finally:
            self.log.close()

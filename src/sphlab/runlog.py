"""A run's messages appended to a log that outlives its job (``sphlab run --append-log``).

Snakemake empties a job's declared log before each attempt, so a run split over attempts
(a time cap, a retry after a kill) would keep only its last attempt's messages. With
``--append-log FILE`` everything the command prints to stdout and stderr also goes to
FILE, opened for appending: a header line (UTC time, host, pid, the batch job's id, the
command), the messages, and an exit line (time, seconds, exit code and what it means).
A run stopped at once by a repeated signal leaves its message there but no exit line
(:meth:`sphlab.signals.StopFlag.also_tell`); one ended by SIGKILL or a lost node leaves
neither. A
traceback that leaves the command goes to FILE before the interpreter prints it, and
the exit line then names the exception.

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


class _Tee(io.TextIOBase):
    """A text stream writing to ``stream`` and to the log file ``log``."""

    def __init__(self, stream, log):
        self.stream = stream
        self.log = log

    def write(self, text: str) -> int:
        n = self.stream.write(text)
        self.log.write(text)
        return n

    def flush(self) -> None:
        self.stream.flush()
        self.log.flush()

    def isatty(self) -> bool:  # a progress bar is drawn only where the user sees it
        return self.stream.isatty()

    def fileno(self) -> int:
        return self.stream.fileno()

    @property
    def encoding(self):
        return getattr(self.stream, "encoding", "utf-8")

    def writable(self) -> bool:
        return True


class AppendedLog:
    """While open (:meth:`open`, then a ``with`` block that closes it), sys.stdout and
    sys.stderr also write to ``path``, appended line by line; :meth:`finish` writes the
    exit line."""

    def __init__(self, path: str | os.PathLike, command: str):
        self.path = Path(path)
        self.command = command
        self.file = None
        self._streams = None
        self._started = 0.0

    def open(self) -> None:
        """Open the file (its directories made), write the header, install the tees;
        OSError if the file cannot be opened (nothing installed then)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = open(self.path, "a", buffering=1, encoding="utf-8",  # noqa: SIM115
                         errors="backslashreplace")
        job = next((f", {v} {os.environ[v]}" for v in JOB_ID_VARIABLES if os.environ.get(v)),
                   "")
        self._started = time.monotonic()
        self.file.write(f"== {_utc()} started on {socket.gethostname()} (pid {os.getpid()}"
                        f"{job}): {self.command}\n")
        self._streams = (sys.stdout, sys.stderr)
        sys.stdout, sys.stderr = _Tee(sys.stdout, self.file), _Tee(sys.stderr, self.file)

    def __enter__(self) -> AppendedLog:
        if self.file is None:
            self.open()
        return self

    def finish(self, code: int, meaning: str) -> None:
        """The exit line: time, seconds since the header, ``code`` and its ``meaning``."""
        self.file.write(f"== {_utc()} ended after {time.monotonic() - self._started:.1f} s: "
                        f"exit {code} ({meaning})\n")

    def __exit__(self, exc_type, exc, tb) -> None:
        sys.stdout, sys.stderr = self._streams
        try:
            if isinstance(exc, Exception):
                self.file.write("".join(traceback.format_exception(exc_type, exc, tb)))
            if exc is not None:  # an error, or a stop raised through the command
                self.file.write(f"== {_utc()} ended by {exc_type.__name__}: {exc}\n")
        finally:
            self.file.close()

"""Signals by flag: SIGINT, SIGTERM and SIGHUP set a flag that the time loop checks
between steps, so that no library call (a netCDF write, say) can swallow them.

The first signal only sets the flag; the run stops at the top of its next step and
removes (or, with checkpoints, keeps) what it wrote. A SIGTERM or SIGHUP within
BATCH_REPEAT_SECONDS of a first SIGTERM or SIGHUP changes nothing: a batch system's stop
often arrives twice within milliseconds (SLURM signals every process of a job step, and
the Snakemake running the job passes it on), and the stop it asks for, with its last
checkpoint, is already under way. Any other second signal (a Ctrl-C, anything after
one, or a SIGTERM repeated later, say by a user whose run is stuck compiling) means
"stop now":
outside a critical section (the writing of a frame or of the file) the command removes
the files registered with :meth:`StopFlag.remove_on_abort` and exits at once, with no
exception travelling through foreign code (a numba compilation, say); inside a critical
section it does so when the section ends. Commands without a loop that checks the flag
(``raise_first``) get :class:`Interrupted` raised at the first signal instead, outside
critical sections. Either way the exit code is 128 + the number of the first signal.

"First" is the order in which Python runs the handlers. Two signals sent microseconds
apart can be taken in either order: each may land on any of the process's threads, Linux
runs the C handlers of signals pending together highest number first, and CPython then
runs the Python handlers of all it has seen in number order.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from contextlib import contextmanager

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: the signals a batch system stops jobs with: one of them repeated soon is one stop
BATCH_STOPS = (signal.SIGTERM, signal.SIGHUP)
BATCH_REPEAT_SECONDS = 2.0  # SLURM's and Snakemake's copies came 2-50 ms apart
WORDS = {signal.SIGHUP: "hung up (SIGHUP)", signal.SIGINT: "interrupted",
         signal.SIGTERM: "terminated (SIGTERM)"}


class Interrupted(BaseException):
    """Raised at a signal in a command without a stepping loop (carries the signal)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopFlag:
    """Callable: true once a handled signal arrived. Use :meth:`installed` around a command.

    ``signal_driven``: only its signal handler changes its value, and Python runs that
    handler between bytecodes, never inside a compiled call; so asking it between
    compiled stretches of steps misses nothing (:func:`sphlab.simulation.run`)."""

    signal_driven = True

    def __init__(self, *, raise_first: bool = False) -> None:
        self.raise_first = raise_first  # for commands without a loop that checks the flag
        self.signum = 0
        self._first_at = 0.0  # time.monotonic() of the first signal
        self._critical = 0
        self._deferred = False
        self._previous: dict[int, object] = {}
        self._abort_paths: list[str] = []
        self._kept_paths: dict[str, frozenset | None] = {}  # path -> first signals or all
        self._told: list = []  # besides stderr, where an at-once stop is said (fileno())

    def __call__(self) -> bool:
        return self.signum != 0

    def remove_on_abort(self, *paths) -> None:
        """Files (and empty directories, after them) to remove if a repeated signal
        ends the command at once."""
        self._abort_paths.extend(os.fspath(p) for p in paths)

    def keep_on_abort(self, *paths, signals=None) -> None:
        """Files a repeated signal leaves in place (a checkpoint and its partial record),
        named in its message, even if registered for removal: always, or only when the
        first signal was one of ``signals``."""
        for p in paths:
            self._kept_paths[os.fspath(p)] = None if signals is None else frozenset(signals)

    def also_tell(self, sink) -> None:
        """Something besides stderr that gets the message of an at-once stop: an object
        with ``fileno()``, -1 once it is closed (an appended log)."""
        self._told.append(sink)

    def stop_telling(self, sink) -> None:
        """Undo :meth:`also_tell`."""
        if sink in self._told:
            self._told.remove(sink)

    def _kept(self) -> list[str]:
        return [p for p, sigs in self._kept_paths.items() if sigs is None or self.signum in sigs]

    def _stop_now(self) -> None:
        kept = self._kept()
        for path in self._abort_paths:  # files, then the directories made for them
            if path in kept:
                continue
            try:
                if os.path.isdir(path) and not os.path.islink(path):
                    os.rmdir(path)
                else:
                    os.unlink(path)
            except OSError:
                pass
        words = WORDS.get(self.signum, "stopped")
        kept = f"; {', '.join(kept)} kept for --resume" if kept else ""
        said = f"sphlab: {words} (twice); stopped at once, no output written{kept}\n".encode()
        for fd in (2, *(sink.fileno() for sink in self._told)):
            try:
                if fd >= 0:
                    os.write(fd, said)
            except OSError:
                pass
        os._exit(128 + self.signum)

    def _handle(self, signum, frame) -> None:
        if not self.signum:
            self.signum = signum
            self._first_at = time.monotonic()
            if not self.raise_first:
                return
        elif (not self.raise_first and self.signum in BATCH_STOPS and signum in BATCH_STOPS
              and time.monotonic() - self._first_at < BATCH_REPEAT_SECONDS):
            return  # the batch system's stop, again: it is under way
        if self._critical:
            self._deferred = True
            return
        if self.raise_first:
            raise Interrupted(self.signum)
        self._stop_now()

    @contextmanager
    def noting(self):
        """A section in which a first signal is only noted, not raised, in a command that
        raises at once (``raise_first``): for steps that must finish together (two files
        renamed into place); the command then ends as one whose signal came late
        (:func:`sphlab.cli._signal_seen_late`: 128 + the signal, its output written)."""
        raise_first, self.raise_first = self.raise_first, False
        try:
            yield
        finally:
            self.raise_first = raise_first

    @contextmanager
    def critical(self):
        """A section that a repeated signal must not break (it acts after it)."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1
            if not self._critical and self._deferred:
                self._deferred = False
                if self.raise_first:
                    raise Interrupted(self.signum)
                self._stop_now()

    @contextmanager
    def installed(self):
        """Handle the signals by this flag for the duration (main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        for sig in HANDLED:
            self._previous[sig] = signal.signal(sig, self._handle)
        try:
            yield self
        finally:
            for sig, old in self._previous.items():
                # once stopping, later signals are ignored while the process exits
                signal.signal(sig, signal.SIG_IGN if self.signum else old)
            self._previous.clear()

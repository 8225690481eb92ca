"""Signals by flag: SIGINT, SIGTERM and SIGHUP set a flag that the time loop checks
between steps, so that no library call (a netCDF write, say) can swallow them.

The first signal only sets the flag (commands without such a loop use
``raise_first``: every signal raises, outside critical sections). A second one, outside a critical section (the
writing of a frame or of the file), raises :class:`Interrupted` at once, for a run that
is stuck before its loop (compiling, planning); inside a critical section it is
remembered and raised when the section ends. Clean-up (removing a partial file) is a
critical section too, and after the command returns further signals are ignored. Either
way the command stops with 128 + the number of the first signal and removes what it had
begun to write.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(BaseException):
    """Raised by a repeated signal outside a critical section (carries the first one)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopFlag:
    """Callable: true once a handled signal arrived. Use :meth:`installed` around a command."""

    def __init__(self, *, raise_first: bool = False) -> None:
        self.raise_first = raise_first  # for commands without a loop that checks the flag
        self.signum = 0
        self._critical = 0
        self._deferred = False
        self._previous: dict[int, object] = {}

    def __call__(self) -> bool:
        return self.signum != 0

    def _handle(self, signum, frame) -> None:
        if not self.signum:
            self.signum = signum
            if not self.raise_first:
                return
        if self._critical:
            self._deferred = True
            return
        raise Interrupted(self.signum)

    @contextmanager
    def critical(self):
        """A section that a repeated signal must not break (it is raised after it)."""
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1
            if not self._critical and self._deferred:
                self._deferred = False
                raise Interrupted(self.signum)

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

"""Send a script's stdout and stderr to the rule's log file (imported first by each script),
and append them to the .attempts.log beside it (sphlab.runlog): Snakemake empties the log
before each attempt, and a job retried with more memory would lose why the first died.

The exit line of an attempt: `exit 0 (ok)` at a normal end; the exception that ended it
(`exit 1 (error: MemoryError)`, after its traceback); `sys.exit`'s code; 130 for a
Ctrl-C; 128 + n for SIGTERM or SIGHUP (the process then ends by that signal, as it would
have). An attempt killed outright (SIGKILL: out of memory, a batch system's hard limit)
leaves its header and messages without an exit line."""

import atexit
import os
import signal
import sys

from sphlab.runlog import AppendedLog


def attempts_path(log: str) -> str:
    """The file every attempt of the job appends to: <log without .log>.attempts.log."""
    return (log[: -len(".log")] if log.endswith(".log") else log) + ".attempts.log"


def redirect(snakemake):
    if not snakemake.log:
        return
    log = snakemake.log[0]
    handle = open(log, "w", buffering=1)  # noqa: SIM115 - lives with the job
    sys.stdout = sys.stderr = handle
    res = snakemake.resources
    asked = ", ".join(f"{k} {getattr(res, k)}" for k in ("mem_mb", "runtime") if hasattr(res, k))
    appended = AppendedLog(attempts_path(log), f"rule {snakemake.rule} ({asked})")
    try:
        appended.open()
    except OSError as exc:  # the job's own log still has everything
        print(f"sphlab: cannot append to {attempts_path(log)!r} ({exc})", flush=True)
        return
    ending = []  # (exit code, meaning), the first that applies
    hook, leave = sys.excepthook, sys.exit

    def note_failure(kind, exc, tb):
        if issubclass(kind, KeyboardInterrupt):
            ending.append((130, "interrupted"))
        else:
            ending.append((1, f"error: {kind.__name__}"))
        hook(kind, exc, tb)  # the traceback, into both files

    def note_exit(code=None):
        number = code if isinstance(code, int) else (0 if code is None else 1)
        ending.append((number, "ok" if number == 0 else "sys.exit"))
        leave(code)

    def finish():
        code, meaning = ending[0] if ending else (0, "ok")
        appended.finish(code, meaning)
        appended.__exit__(None, None, None)

    def stopped(signum, frame):
        words = {signal.SIGTERM: "terminated (SIGTERM)", signal.SIGHUP: "hung up (SIGHUP)"}
        appended.finish(128 + signum, words[signum])
        appended.__exit__(None, None, None)
        atexit.unregister(finish)
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)  # end by the signal, as without this handler

    sys.excepthook = note_failure
    sys.exit = note_exit
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, stopped)
    atexit.register(finish)

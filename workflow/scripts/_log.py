"""Send a script's stdout and stderr to the rule's log file (imported first by each script),
and append them to the .attempts.log beside it (sphlab.runlog): Snakemake empties the log
before each attempt, and a job retried with more memory would lose why the first died."""

import atexit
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
    failed = []
    hook = sys.excepthook

    def note_failure(kind, exc, tb):
        failed.append(kind.__name__)
        hook(kind, exc, tb)  # the traceback, into both files

    def finish():
        if failed:
            appended.finish(1, f"error: {failed[0]}")
        else:
            appended.finish(0, "ok")
        appended.__exit__(None, None, None)

    sys.excepthook = note_failure
    atexit.register(finish)

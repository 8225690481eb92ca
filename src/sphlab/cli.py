"""Command line: sphlab run | info | snapshot | export | compile | server | scenarios |
keys.

Exit codes of sphlab run: 0 the run finished with status ok; 3 the run became
unstable (the file is written, with status = unstable); 2 bad config or usage (nothing
written); 1 any other error (nothing written, except that a run which has saved a
checkpoint keeps it, with its partial record, for --resume); 130 interrupted (Ctrl-C), 143 terminated
(SIGTERM) and 129 hung up (SIGHUP): nothing written, except a checkpoint for --resume
after SIGTERM or SIGHUP when time.checkpoint_every is set, and after any of them in a run
(or extension) resumed from a checkpoint. Exit codes of sphlab compile:
0 every kernel ready (a kernel whose recorded signature no longer fits is skipped with
a warning), 1 an unreadable signature file or a compiling process that died, 2 usage,
130/143/129 stopped (its processes are ended at once).

Start-up: this module imports only the standard library at the top; every command
imports what it needs (numba, netCDF4, xarray, matplotlib) inside its own function, so
sphlab --help, keys, scenarios and info never load numba or xarray.
The help texts are plain text (no markup), as argparse prints them verbatim.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import signal
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNSTABLE = 0, 1, 2, 3
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143  # 128 + SIGINT, 128 + SIGTERM


class _Version(argparse.Action):
    """--version: the installed version, looked up only when asked for."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from sphlab import __version__

        print(f"sphlab {__version__}")  # on stdout, as argparse's own version action
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sphlab", description="2D SPH simulations with CF netCDF run records.",
        epilog="Exit codes of run: 0 ok; 3 the run became unstable (file written, status = "
               "unstable); 2 bad config or usage; 1 other error; 130 interrupted; 143 "
               "terminated; 129 hung up. Nothing is written on 1, 2, 129, 130 or 143, "
               "except the checkpoint and partial record of a run with "
               "time.checkpoint_every, for --resume (after SIGTERM, SIGHUP or an error "
               "once a checkpoint is saved, or any signal in a resumed run).")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run a simulation and write its netCDF run record")
    r.add_argument("config", nargs="?", help="YAML config (default: built-in defaults)")
    r.add_argument("-o", "--output", help="output netCDF file (run.nc); with --extend, "
                   "default: the extended record itself")
    r.add_argument("--resume", action="store_true",
                   help="continue from OUTPUT.checkpoint if there is one (else start "
                        "afresh); also for --extend")
    r.add_argument("--restart-stale", action="store_true",
                   help="with --resume: a checkpoint made for another run (another "
                        "config) is removed with its partial record and the run starts "
                        "afresh, saying so (the workflow passes it: Snakemake reruns a job "
                        "whose config changed); an unreadable one, or one whose partial "
                        "record a running process holds, is refused as without it")
    r.add_argument("--extend", metavar="RUN.nc",
                   help="continue a finished run record to a later time.t_end (--set)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (dotted for nested sections); repeatable")
    r.add_argument("--threads", type=int, default=None,
                   help="numba threads (default: NUMBA_NUM_THREADS or all cores)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument("--max-steps", type=_positive_int, default=None, metavar="N",
                   help="refuse runs of more steps (default 10,000,000)")
    r.add_argument("--max-memory-gb", type=_positive_float, default=None, metavar="GB",
                   help="refuse runs estimated to need more memory (default 80%% of RAM)")
    r.add_argument("--max-output-gb", type=_positive_float, default=None, metavar="GB",
                   help="refuse runs whose record would be larger (default 50 GB)")
    r.add_argument("--append-log", metavar="FILE",
                   help="also append what the command prints to FILE, between a header "
                        "line and an exit line, so that the messages of every attempt of "
                        "a job survive (a job's own log is emptied before each attempt)")
    i = sub.add_parser("info", help="summarize a run record")
    i.add_argument("file", help="run record (run.nc, or the run.nc.partial of an "
                                "unfinished run)")
    sn = sub.add_parser("snapshot", help="plot particles at chosen times (PNG or PDF)")
    sn.add_argument("file", help="run record (run.nc)")
    sn.add_argument("-o", "--output", required=True, help="figure file (.png or .pdf)")
    sn.add_argument("--times", type=float, nargs="+", default=None,
                    help="times (s); the nearest saved frames are shown (default: 0, a "
                         "third, two thirds and the end of the run)")
    sn.add_argument("--color-by", choices=("fluid", "speed"), default="speed",
                    help="colour the particles by |v| with a colour bar (speed, the "
                         "default) or by fluid with a legend")
    mv = sub.add_parser("movie", help="render a run record as an MP4 movie (and a GIF preview)",
                        description="Render the run's saved frames (at most --max-frames, "
                                    "evenly spread) to an H.264 MP4 and, with --gif, a "
                                    "half-size GIF preview of every second frame; both are "
                                    "written only when complete.")
    mv.add_argument("file", help="run record (run.nc)")
    mv.add_argument("-o", "--output", required=True, help="movie file (.mp4)")
    mv.add_argument("--gif", default=None, help="also write a GIF preview to this file (.gif)")
    mv.add_argument("--fps", type=_positive_int, default=20,
                    help=f"frames per second (default 20, at most {MAX_MOVIE_FPS})")
    mv.add_argument("--max-frames", type=_positive_int, default=120,
                    help=f"at most this many frames (default 120, at most {MAX_MOVIE_FRAMES}: "
                         "each is kept in memory, about 2 MB with its GIF copy)")
    mv.add_argument("--color-by", choices=("fluid", "speed"), default=None,
                    help="colour by fluid with a legend or by |v| with a colour bar "
                         "(default: fluid when the run has two fluids, else speed)")
    mv.add_argument("--title", default=None,
                    help="text before the time in each frame's title (default: the scenario)")
    mv.add_argument("--quiet", action="store_true", help="no progress output")
    ex = sub.add_parser("export", help="write a run record as VTK files for ParaView/VisIt",
                        description="Write one .vtu file per saved frame and a .pvd time "
                                    "series (open the .pvd in ParaView or VisIt).")
    ex.add_argument("file", help="run record (run.nc)")
    ex.add_argument("-o", "--output", required=True,
                    help="output directory (made if missing; existing files of the same "
                         "names are replaced, and frames of an earlier export of the same "
                         "name beyond this one's removed)")
    ex.add_argument("--name", default=None,
                    help="the series' file name, NAME.pvd and NAME_0000.vtu, ... (default: "
                         "the record's name without .nc or .nc.partial; the runs of a sweep "
                         "share names such as kappa~100.0, so give each its own NAME or "
                         "directory)")
    c = sub.add_parser("compile", help="compile the numba kernels before the first run, "
                       "in parallel (kept in numba's cache)",
                       description="Compile every kernel a run may call, for the argument "
                                   "types runs use, in JOBS processes at once, so that "
                                   "the first runs on this machine only load them.")
    c.add_argument("--jobs", type=_positive_int, default=None,
                   help="processes (default: the number of cores)")
    c.add_argument("--append-log", metavar="FILE",
                   help="also append what the command prints to FILE, between a header "
                        "line and an exit line (as sphlab run --append-log)")
    c.add_argument("--quiet", action="store_true", help="no progress output")
    sv = sub.add_parser("server", help="the warm servers that start runs in under a second",
                        description="sphlab run hands its run to a warm server of the same "
                                    "Python, sources and environment when one is running "
                                    "(SPHLAB_SERVER=auto, the default), and otherwise starts "
                                    "one after the run; SPHLAB_SERVER=off never does. A "
                                    "server exits after SPHLAB_SERVER_IDLE seconds (600) "
                                    "without a request.")
    sv.add_argument("action", choices=("status", "stop"),
                    help="status: list the servers; stop: end them (runs they started "
                         "go on)")
    sub.add_parser("scenarios", help="list the scenarios")
    k = sub.add_parser("keys", help="list every config key with its default and meaning")
    k.add_argument("--scenario", default="dam_break",
                   help="the scenario whose own section is listed (default dam_break)")
    return ap


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a whole number > 0") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a whole number > 0")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a number > 0") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"got {text!r}; expected a finite number > 0")
    return value


def _limits(args):
    from dataclasses import replace

    from sphlab.limits import RUN_FLAGS, STUDY_KEYS, Limits

    limits = Limits()
    if "SPHLAB_RUN_LIMITS" in os.environ:  # a study's job: its limits are run_limits keys
        limits = replace(limits, raise_with=tuple(
            (k, f"{STUDY_KEYS[k]} ({flag} of sphlab run)") for k, flag in RUN_FLAGS.items()))
    if args.max_steps is not None:
        limits = replace(limits, max_steps=args.max_steps)
    if args.max_memory_gb is not None:
        limits = replace(limits, max_memory=args.max_memory_gb * 1e9)
    if args.max_output_gb is not None:
        limits = replace(limits, max_output=args.max_output_gb * 1e9)
    return limits


def _write_failure(out: str, exc: BaseException) -> str:
    """Why writing ``out`` failed, in words (a full disk is named as such)."""
    import errno
    import shutil

    parent = Path(out).parent if str(Path(out).parent) else Path(".")
    try:
        usage = shutil.disk_usage(parent)
    except OSError:
        usage = None
    code = getattr(exc, "errno", None)
    other = (errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS, errno.EISDIR,
             errno.ENOTDIR)  # errors that say why themselves, whatever the free space
    nearly_full = (usage is not None and usage.total > 0 and usage.free < 2**20
                   and code not in other)  # (a pseudo file system such as /proc has none)
    if code in (errno.ENOSPC, errno.EDQUOT) or nearly_full:
        free = usage.free if usage is not None else "?"
        return f"the disk holding {str(parent)!r} is full ({free} bytes free)"
    if getattr(exc, "errno", None) == errno.EROFS:
        return f"{str(parent)!r} is on a read-only file system"
    return str(exc) or type(exc).__name__


READERS = ("info", "snapshot", "movie", "export")  # commands that only read records


def main(argv: list[str] | None = None) -> int:
    from sphlab.signals import WORDS, Interrupted, StopFlag

    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    # for the record's history and logs, quoted so that it can be pasted into a shell
    args.command_line = shlex.join(["sphlab", *argv])
    if args.command != "run" and hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # a closed pipe ends output quietly
    if args.command in READERS and "netCDF4" not in sys.modules:
        # a run's writer holds an HDF5 lock on its .partial record: a reader would be
        # refused as if the file were damaged ("HDF error"); readers only read
        os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")
    flag = StopFlag(raise_first=args.command != "run")
    commands = {"info": _info, "scenarios": _scenarios, "keys": _keys, "snapshot": _snapshot,
                "movie": _movie, "export": _export, "compile": _compile, "server": _server}
    args.stop = flag  # for commands that check it between their steps (export)
    try:
        with flag.installed():
            if args.command == "run":
                return _run(args, flag)
            if args.command == "compile" and args.append_log is not None:
                return _appending(args, flag, [],
                                  lambda: _signal_seen_late(flag, _compile(args)))
            return _signal_seen_late(flag, commands[args.command](args))
    except (Interrupted, KeyboardInterrupt) as exc:
        signum = getattr(exc, "signum", 2)
        print(f"sphlab: {WORDS.get(signum, 'stopped')}; no output written",
              file=sys.stderr)
        return 128 + signum


def _signal_seen_late(flag, code: int) -> int:
    """The exit code of a command that ended although a signal came (its exception
    swallowed in a C extension: netCDF4 can): 128 + the signal, said once."""
    from sphlab.signals import WORDS

    if not flag() or code >= 128:
        return code
    print(f"sphlab: {WORDS.get(flag.signum, 'stopped')}, seen only as the command ended "
          "(its output, if any, is written)", file=sys.stderr)
    return 128 + flag.signum


def _run(args, flag) -> int:
    if args.extend is None and args.output is None:
        print("sphlab: run: -o/--output is required (except with --extend)", file=sys.stderr)
        return EXIT_USAGE
    if args.extend is not None and args.config:
        print("sphlab: run: --extend takes the record's own config; give no CONFIG",
              file=sys.stderr)
        return EXIT_USAGE
    if args.restart_stale and not args.resume:
        print("sphlab: run: --restart-stale acts on a checkpoint that --resume cannot "
              "resume; give it with --resume", file=sys.stderr)
        return EXIT_USAGE
    from sphlab.checkpoint import CHECKPOINT_SUFFIX, PARTIAL_SUFFIX
    from sphlab.paths import OutputPathError, check_output, sibling

    out = args.output if args.output is not None else args.extend
    try:
        check_output(out, [args.config] if args.extend is None else [],
                     beside=(CHECKPOINT_SUFFIX, PARTIAL_SUFFIX), netcdf=True)
        if args.append_log is not None:
            check_output(args.append_log, [args.config, args.extend, out,
                                           *(sibling(out, s) for s in (CHECKPOINT_SUFFIX,
                                                                       PARTIAL_SUFFIX))],
                         option="--append-log",
                         inputs_are="one of the files the run reads or writes",
                         replaced=False)
    except OutputPathError as exc:
        print(f"sphlab: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.append_log is None:
        return _run_checked(args, flag, out)
    return _appending(args, flag, None, lambda: _run_checked(args, flag, out))


def _appending(args, flag, inputs, body) -> int:
    """``body()`` with what the command prints appended to ``args.append_log``
    (:class:`sphlab.runlog.AppendedLog`), then its exit line. ``inputs``: files the log
    must not be (None: already checked)."""
    from sphlab.paths import OutputPathError, check_output
    from sphlab.runlog import AppendedLog

    if inputs is not None:
        try:
            check_output(args.append_log, inputs, option="--append-log", replaced=False)
        except OutputPathError as exc:
            print(f"sphlab: {exc}", file=sys.stderr)
            return EXIT_USAGE
    same = _same_as_output_stream(args.append_log)
    if same:
        print(f"sphlab: --append-log: {args.append_log!r} is the command's {same} already; "
              "expected another file (both would write it)", file=sys.stderr)
        return EXIT_USAGE
    log = AppendedLog(args.append_log, args.command_line)
    try:
        log.open()
    except OSError as exc:
        print(f"sphlab: --append-log: cannot append to {args.append_log!r} "
              f"({exc.strerror or exc})", file=sys.stderr)
        return EXIT_ERROR
    flag.also_tell(log)
    try:
        with log:
            code = body()
            log.finish(code, _meaning(code))
    finally:
        flag.stop_telling(log)
    return code


def _same_as_output_stream(path: str) -> str:
    """'standard output' or 'standard error' if ``path`` is the file that stream writes
    (a shell's ``> run.log``), else ''."""
    try:
        st = os.stat(path)
    except OSError:
        return ""
    for fd, name in ((1, "standard output"), (2, "standard error")):
        try:
            if os.path.samestat(st, os.fstat(fd)):
                return name
        except OSError:
            pass
    return ""


def _meaning(code: int) -> str:
    """What an exit code of sphlab run (or compile) means, for the exit line of
    --append-log."""
    from sphlab.signals import WORDS

    if code > 128 and code - 128 in WORDS:
        return WORDS[code - 128]
    return {EXIT_OK: "ok", EXIT_ERROR: "error", EXIT_USAGE: "bad config or usage",
            EXIT_UNSTABLE: "unstable, record written"}.get(code, "exit code")


def _left(out: str) -> str:
    """'; <checkpoint> and <partial record> are left as they were' for the side files of
    ``out`` that exist after a refusal (an earlier run's work, or this one's), else ''."""
    from sphlab.checkpoint import CHECKPOINT_SUFFIX, PARTIAL_SUFFIX
    from sphlab.paths import sibling

    there = [str(p) for p in (sibling(out, CHECKPOINT_SUFFIX), sibling(out, PARTIAL_SUFFIX))
             if os.path.lexists(p)]
    if not there:
        return ""
    verb = "are left as they were" if len(there) > 1 else "is left as it was"
    return f"; {' and '.join(there)} {verb}"


def _remove_stale(out: str) -> list[str]:
    """Remove the checkpoint and partial record beside ``out``, which --restart-stale
    found made for another run; the names of those removed. A partial record that a
    process holds locked (HDF5 locks a file it writes) is another run still writing
    there: CheckpointError, and nothing is removed."""
    from sphlab.checkpoint import (CHECKPOINT_SUFFIX, PARTIAL_SUFFIX, CheckpointError,
                                   held_by_a_writer)
    from sphlab.paths import sibling

    ckpt, partial = sibling(out, CHECKPOINT_SUFFIX), sibling(out, PARTIAL_SUFFIX)
    if os.path.isfile(partial) and held_by_a_writer(partial):
        raise CheckpointError(f"{partial}: locked by a process writing it (another run "
                              f"of {out} still going?); --restart-stale removes "
                              "nothing in use")
    removed = []
    for p in (ckpt, partial):
        if os.path.lexists(p):
            os.remove(p)
            removed.append(str(p))
    return removed


def _run_checked(args, flag, out: str) -> int:
    """sphlab run once its output paths are checked."""
    from sphlab.spec import ConfigError
    from sphlab.startup import lean_cache_loads

    lean_cache_loads()  # start-up: cached kernels load without numba's full refresh
    if args.threads is not None:
        import numba

        if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
            print(f"sphlab: --threads: got {args.threads}; expected 1.."
                  f"{numba.config.NUMBA_NUM_THREADS}", file=sys.stderr)
            return EXIT_USAGE
        numba.set_num_threads(args.threads)

    from sphlab.neighbors import check_search_setting
    from sphlab.codepaths import check_forces_setting

    try:
        check_search_setting()
        check_forces_setting()
    except ValueError as exc:
        print(f"sphlab: {exc}", file=sys.stderr)
        return EXIT_USAGE
    from sphlab.checkpoint import CheckpointError, CheckpointInTheWay, RecordError
    from sphlab.load import load_config
    from sphlab.runner import Failed, Stopped, extend, simulate
    from sphlab.signals import WORDS

    progress, bar = _progress(args)
    command = f"{args.command_line} (working directory {_working_directory()})"

    def start(resume: bool):
        if args.extend is not None:
            return extend(args.extend, args.overrides, out, progress=progress,
                          command=command, stop=flag, resume=resume, limits=_limits(args))
        cfg = load_config(args.config, args.overrides)
        if flag():
            return None
        from sphlab.scenarios import get_scenario

        for note in get_scenario(cfg.scenario).notes(cfg):
            print(f"sphlab: warning: {note}", file=sys.stderr)
        return simulate(cfg, out, progress=progress, command=command, stop=flag,
                        resume=resume, limits=_limits(args))

    try:
        try:
            result = start(args.resume)
        except CheckpointError as exc:
            if not (args.restart_stale and exc.foreign):  # an unreadable one may be ours
                raise
            removed = _remove_stale(out)
            why = str(exc).split("; remove it")[0]  # the advice is what follows
            print(f"sphlab: not resumed: {why}; --restart-stale: removed "
                  f"{' and '.join(removed)}, the run starts afresh", file=sys.stderr)
            result = start(False)
        if result is None:
            print(f"sphlab: {WORDS.get(flag.signum, 'stopped')} before the run started; "
                  "no output written", file=sys.stderr)
            return 128 + flag.signum
    except ConfigError as exc:
        print(f"sphlab: config error: {exc}{_left(out)}", file=sys.stderr)
        return EXIT_USAGE
    except CheckpointInTheWay as exc:
        print(f"sphlab: run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RecordError as exc:
        print(f"sphlab: --extend: {exc}{_left(out)}", file=sys.stderr)
        return EXIT_USAGE
    except CheckpointError as exc:
        print(f"sphlab: cannot resume: {exc}", file=sys.stderr)  # it names the files
        return EXIT_USAGE
    except Stopped as exc:
        kept = (f"; checkpoint kept in {exc.checkpoint} (continue with --resume)"
                if exc.checkpoint else "; no output written")
        if exc.discarded is not None:
            kept += (f", and the run's checkpoint of step {exc.discarded} removed (an "
                     "interrupt aborts the run; SIGTERM or SIGHUP keep its checkpoint for "
                     "--resume)")
        print(f"sphlab: {WORDS.get(exc.signum, 'stopped')}{kept}", file=sys.stderr)
        return 128 + exc.signum
    except Failed as exc:  # the work up to the checkpoint is kept
        err = exc.error
        if isinstance(err, MemoryError):
            what = "out of memory"
        elif isinstance(err, OSError) or any(w in str(err) for w in ("NetCDF", "HDF")):
            what = f"cannot write {out!r}: {_write_failure(out, err)}"
        else:
            what = f"the run failed ({type(err).__name__}: {err})"
        print(f"sphlab: {what}; the checkpoint of step {exc.step} is kept in "
              f"{exc.checkpoint} with the partial record {exc.partial}: once fixed, the "
              "same command with --resume continues from there", file=sys.stderr)
        return EXIT_ERROR
    except (OSError, RuntimeError) as exc:  # netCDF reports a full disk as a RuntimeError
        print(f"sphlab: cannot write {out!r}: {_write_failure(out, exc)}; nothing written",
              file=sys.stderr)
        return EXIT_ERROR
    finally:
        if bar is not None:
            bar.close()
    if result.status != "ok":
        print(f"sphlab: run UNSTABLE at step {result.step}: {result.reason}; "
              f"written to {out} (status = unstable)", file=sys.stderr)
        return EXIT_UNSTABLE
    if not args.quiet:
        print(f"sphlab: wrote {out} ({result.n_frames} frames; the time steps took "
              f"{result.wall_seconds:.1f} s)", file=sys.stderr)
    return EXIT_OK


def _server(args) -> int:
    from datetime import UTC, datetime

    from sphlab import serving

    folder = serving.server_dir_path()
    if not os.path.lexists(folder):
        print(f"sphlab: no servers ({folder} does not exist)")
        return EXIT_OK
    try:
        serving.server_dir(create=False)
    except serving.ServerDirError as exc:
        print(f"sphlab: server: {exc}", file=sys.stderr)
        return EXIT_ERROR
    found = serving.servers() if args.action == "status" else serving.stop_servers()
    if not found:
        print(f"sphlab: no servers in {folder}")
        return EXIT_OK
    verb = "stopped" if args.action == "stop" else "running"
    for s in found:
        started = (datetime.fromtimestamp(s["started"], UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
                   if isinstance(s["started"], (int, float)) else "?")
        state = "serving" if s["serving"] else "warming up"
        state = state if verb == "running" else f"was {state}"
        print(f"{verb}: server {s['key']} pid {s['pid']} ({state}), started {started}, "
              f"{s['python']}; log {s['log']}")
    return EXIT_OK


def _working_directory() -> str:
    """The directory the command runs in (its relative paths are relative to it), for the
    record's history; a directory removed under the command is said to be so."""
    try:
        return shlex.quote(os.getcwd())
    except OSError:
        return "unknown (removed)"


def _progress(args):
    """(progress callback, tqdm bar or None): a bar on a terminal, else a line every 10 %."""
    from sphlab.simulation import text_progress

    if args.quiet:
        return None, None
    if not sys.stderr.isatty():
        return text_progress(), None
    from tqdm import tqdm

    from sphlab.runlog import terminal

    bar = tqdm(total=None, unit="step", desc="sphlab", dynamic_ncols=True,
               file=terminal(sys.stderr))  # not into an appended log

    def progress(step, n_steps):
        bar.total = n_steps
        bar.n = step
        bar.refresh()

    return progress, bar


def _input_problem(path: str) -> str:
    """Why the record ``path`` given to info, snapshot or export cannot even be opened
    ('' if it is a regular file): missing, a directory, a FIFO, ... (a usage error)."""
    import stat

    try:
        st = os.stat(path)
    except FileNotFoundError:
        return f"no such file {path!r}"
    except OSError as exc:
        return f"cannot open {path!r} ({exc.strerror})"
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        return f"{path!r} is {kind}; expected a run record file (run.nc)"
    return ""


def _info(args) -> int:
    from sphlab.io import record_problem, summarize

    problem = _input_problem(args.file)
    if problem:
        print(f"sphlab: info: {problem}", file=sys.stderr)
        return EXIT_USAGE
    problem = record_problem(args.file, "info")
    if problem:
        print(f"sphlab: info: {args.file!r} is not a sphlab run record ({problem})",
              file=sys.stderr)
        return EXIT_ERROR
    try:
        text = summarize(args.file)
    except (OSError, RuntimeError) as exc:  # a damaged chunk, found only when read
        print(f"sphlab: info: cannot read {args.file!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    try:
        print(text, flush=True)
    except BrokenPipeError:  # `sphlab info run.nc | head -c1`: the reader left, as with cat
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_OK


#: the figure formats of sphlab snapshot
_SNAPSHOT_SUFFIXES = (".png", ".pdf")
MAX_SNAPSHOT_TIMES = 16  # panels of a snapshot figure (one row)


def _snapshot(args) -> int:
    import numpy as np

    from sphlab.io import make_dirs, open_run, record_problem, remove_made_dirs, write_atomically
    from sphlab.plotting import plot_snapshots

    problem = _input_problem(args.file)
    if problem:
        print(f"sphlab: snapshot: {problem}", file=sys.stderr)
        return EXIT_USAGE
    name = Path(args.output).name
    if name.lower() in _SNAPSHOT_SUFFIXES:  # '.png' is a hidden name with no extension
        print(f"sphlab: snapshot: --output {args.output!r} has no name before the "
              "extension; expected a file name ending in .png or .pdf (e.g. fig.png)",
              file=sys.stderr)
        return EXIT_USAGE
    if Path(args.output).suffix.lower() not in _SNAPSHOT_SUFFIXES:
        print(f"sphlab: snapshot: --output {args.output!r}; expected a file name ending in "
              ".png or .pdf (e.g. fig.png)", file=sys.stderr)
        return EXIT_USAGE
    bad = [t for t in args.times or () if not (math.isfinite(t) and t >= 0)]
    if bad:
        print(f"sphlab: snapshot: --times: got {bad[0]}; expected finite times >= 0 (s)",
              file=sys.stderr)
        return EXIT_USAGE
    if len(args.times or ()) > MAX_SNAPSHOT_TIMES:
        print(f"sphlab: snapshot: --times: got {len(args.times)} times; expected at most "
              f"{MAX_SNAPSHOT_TIMES} (one panel each, in one row)", file=sys.stderr)
        return EXIT_USAGE
    from sphlab.paths import OutputPathError, check_output

    try:
        check_output(args.output, [args.file])
    except OutputPathError as exc:
        print(f"sphlab: snapshot: {exc}", file=sys.stderr)
        return EXIT_USAGE
    problem = record_problem(args.file, "snapshot")
    if problem:
        print(f"sphlab: snapshot: {args.file!r} is not a sphlab run record ({problem})",
              file=sys.stderr)
        return EXIT_ERROR
    try:
        ds = open_run(args.file)
    except (OSError, RuntimeError, ValueError, TypeError) as exc:  # xarray's CF decoding
        print(f"sphlab: snapshot: cannot read {args.file!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    with ds:
        if not ds.sizes.get("time"):
            print(f"sphlab: snapshot: {args.file!r} has no saved frames", file=sys.stderr)
            return EXIT_ERROR
        saved = ds["time"].values
        t_last = float(saved[-1])
        if args.times is None:  # the run's start, thirds and end (its last saved frame)
            args.times = [0.0, t_last / 3, 2 * t_last / 3, t_last]
        for t in args.times:
            if t > t_last:
                print(f"sphlab: snapshot: t = {t:g} s is after the last saved frame "
                      f"(t = {t_last:g} s); that frame is shown", file=sys.stderr)
        times, frames = [], {}  # one panel a saved frame: times sharing one are drawn once
        for t in args.times:
            frame = int(np.argmin(np.abs(saved - t)))
            if frame in frames:
                print(f"sphlab: snapshot: t = {t:g} s shows the same saved frame as t = "
                      f"{frames[frame]:g} s (t = {float(saved[frame]):g} s); drawn once",
                      file=sys.stderr)
                continue
            frames[frame] = t
            times.append(t)
        # written next to the target, then renamed: never a half-written figure; missing
        # parent directories are made, and removed again if the figure is not written
        made = []
        try:
            made = make_dirs(Path(args.output).parent)
            write_atomically(args.output, lambda tmp: plot_snapshots(
                ds, times, tmp, color_by=args.color_by), suffix=Path(args.output).suffix)
        except OSError as exc:
            remove_made_dirs(made)
            print(f"sphlab: snapshot: cannot write {args.output!r}: "
                  f"{_write_failure(args.output, exc)}", file=sys.stderr)
            return EXIT_ERROR
        except RuntimeError as exc:  # netCDF: a damaged chunk, found only when read
            remove_made_dirs(made)
            print(f"sphlab: snapshot: cannot read {args.file!r}: {exc}", file=sys.stderr)
            return EXIT_ERROR
        except BaseException:
            remove_made_dirs(made)
            raise
    return EXIT_OK


MAX_MOVIE_FRAMES = 2000  # frames held in memory while the movie is encoded
MAX_MOVIE_FPS = 120


def _movie_memory(path: str, max_frames: int) -> tuple[float, float]:
    """(bytes a movie of the record at ``path`` needs, sphlab.study.movie_need_bytes of its
    uncompressed size; the bytes allowed, sphlab.limits.default_max_memory)."""
    import netCDF4
    import numpy as np

    from sphlab.limits import default_max_memory
    from sphlab.study import movie_need_bytes

    with netCDF4.Dataset(path) as ds:
        size = sum(float(np.prod(v.shape, dtype=float)) * v.dtype.itemsize
                   for v in ds.variables.values() if hasattr(v.dtype, "itemsize"))
        frames = min(max_frames, ds.dimensions["time"].size)
    return movie_need_bytes(size, frames), default_max_memory()


def _movie(args) -> int:
    from sphlab.io import make_dirs, open_run, record_problem, remove_made_dirs
    from sphlab.signals import Interrupted
    from sphlab.movie import frame_indices, write_movie
    from sphlab.paths import OutputPathError, check_output
    from sphlab.study import MOVIE_FRAME_BYTES

    problem = _input_problem(args.file)
    if problem:
        print(f"sphlab: movie: {problem}", file=sys.stderr)
        return EXIT_USAGE
    for flag, path, suffix in (("--output", args.output, ".mp4"), ("--gif", args.gif, ".gif")):
        if path is None:
            continue
        if Path(path).suffix.lower() != suffix or Path(path).name.lower() == suffix:
            print(f"sphlab: movie: {flag} {path!r}; expected a file name ending in {suffix} "
                  f"(e.g. run{suffix})", file=sys.stderr)
            return EXIT_USAGE
    for flag, value, top in (("--fps", args.fps, MAX_MOVIE_FPS),
                             ("--max-frames", args.max_frames, MAX_MOVIE_FRAMES)):
        if value > top:
            print(f"sphlab: movie: {flag}: got {value}; expected at most {top}",
                  file=sys.stderr)
            return EXIT_USAGE
    try:
        for flag, path in (("-o/--output", args.output), ("--gif", args.gif)):
            if path is not None:
                check_output(path, [args.file], option=flag)
    except OutputPathError as exc:
        print(f"sphlab: movie: {exc}", file=sys.stderr)
        return EXIT_USAGE
    problem = record_problem(args.file, "snapshot")  # a movie draws what a snapshot does
    if problem:
        print(f"sphlab: movie: {args.file!r} is not a sphlab run record ({problem})",
              file=sys.stderr)
        return EXIT_ERROR
    need, allowed = _movie_memory(args.file, args.max_frames)
    if need > allowed:
        print(f"sphlab: movie: {args.file!r} with --max-frames {args.max_frames} needs about "
              f"{need / 1e9:.1f} GB (the record loaded, {MOVIE_FRAME_BYTES / 1e6:g} MB a "
              "frame); "
              f"expected at most {allowed / 1e9:.1f} GB (80 % of this machine's memory or "
              "its cgroup's limit): give fewer --max-frames, or make the movie where there "
              "is more memory", file=sys.stderr)
        return EXIT_USAGE
    try:
        ds = open_run(args.file)
        with ds:
            ds = ds.load()
    except (OSError, RuntimeError, ValueError, TypeError) as exc:  # xarray's CF decoding
        print(f"sphlab: movie: cannot read {args.file!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    if not ds.sizes.get("time"):
        print(f"sphlab: movie: {args.file!r} has no saved frames", file=sys.stderr)
        return EXIT_ERROR
    shown = {"next": 0}

    def progress(k: int, n: int) -> None:
        if args.quiet:
            return
        pct = 100 * k // n
        if pct >= shown["next"] or k == n:
            print(f"sphlab: movie: frame {k}/{n} ({pct}%)", file=sys.stderr, flush=True)
            shown["next"] = pct - pct % 10 + 10

    def check() -> None:
        if args.stop():  # a signal whose exception was swallowed (a C extension, a pipe)
            raise Interrupted(args.stop.signum)

    n = len(frame_indices(ds.sizes["time"], args.max_frames))
    made = []  # missing parent directories, removed again if the movie is not written
    try:
        for path in (args.output, args.gif):
            if path is not None:
                made = make_dirs(Path(path).parent) + made  # the last made first
        write_movie(ds, args.output, args.gif, fps=args.fps, max_frames=args.max_frames,
                    color_by=args.color_by, title=args.title, progress=progress, check=check,
                    renaming=args.stop.noting)
    except OSError as exc:
        remove_made_dirs(made)
        named = {str(Path(f)): f for f in (args.output, args.gif) if f is not None}
        target = named.get(str(exc.filename), args.output)
        print(f"sphlab: movie: cannot write {target!r}: {_write_failure(target, exc)}",
              file=sys.stderr)
        return EXIT_ERROR
    except BaseException:
        remove_made_dirs(made)
        raise
    wrote = args.output + (f" and {args.gif}" if args.gif else "")
    print(f"sphlab: wrote {wrote} ({n} frame{'s' * (n != 1)} at {args.fps} fps)", file=sys.stderr)
    note = _status_note(args.file)
    if note:
        print(f"sphlab: movie: note: {note}", file=sys.stderr)
    return EXIT_OK


def _export(args) -> int:
    from sphlab.export import ExportError, export_vtk

    problem = _input_problem(args.file)
    if problem:
        print(f"sphlab: export: {problem}", file=sys.stderr)
        return EXIT_USAGE
    try:
        pvd = export_vtk(args.file, args.output, stop=args.stop, name=args.name)
    except ExportError as exc:
        print(f"sphlab: export: {exc}", file=sys.stderr)
        return EXIT_USAGE if exc.usage else EXIT_ERROR
    except OSError as exc:
        print(f"sphlab: export: cannot write {args.output!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except RuntimeError as exc:  # netCDF: a damaged chunk, found only when read
        print(f"sphlab: export: cannot read {args.file!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    print(f"sphlab: wrote {pvd} (open it in ParaView or VisIt)", file=sys.stderr)
    note = _status_note(args.file)
    if note:
        print(f"sphlab: export: note: {note}", file=sys.stderr)
    return EXIT_OK


def _status_note(path: str) -> str:
    """What a reader of an exported record should know of its status: '' for a run that
    ran to its end; else that it is unstable (from which step, why) or unfinished."""
    import netCDF4

    try:
        with netCDF4.Dataset(path) as ds:
            attrs = {k: ds.getncattr(k) for k in ("status", "unstable_step", "unstable_reason")
                     if k in ds.ncattrs()}
    except (OSError, RuntimeError):  # gone or unreadable since: the export itself is done
        return ""
    status = str(attrs.get("status", "ok"))
    if status == "ok":
        return ""
    if status == "unstable":
        return (f"the run became unstable at step {attrs.get('unstable_step')} "
                f"({attrs.get('unstable_reason', '')}); its frames end there")
    return (f"the record's status is {status!r}: an unfinished run's frames (a partial "
            "record), not a finished run")


def _compile(args) -> int:
    from concurrent.futures.process import BrokenProcessPool

    from sphlab.precompile import SignatureError, compile_kernels, read_signatures

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    try:
        entries = read_signatures()
    except SignatureError as exc:
        print(f"sphlab: compile: {exc}", file=sys.stderr)
        return EXIT_ERROR
    t0 = time.perf_counter()
    say = None if args.quiet else (lambda line: print(f"sphlab: {line}", file=sys.stderr))
    try:
        done = compile_kernels(entries, jobs, progress=say)
    except BrokenProcessPool as exc:
        print(f"sphlab: compile: a compiling process died: {exc}", file=sys.stderr)
        return EXIT_ERROR
    outcomes = [o for _, _, o in done]
    skipped = [(k, o) for k, _, o in done if o.startswith("skipped")]
    for kernel, outcome in skipped:
        print(f"sphlab: compile: warning: {kernel} {outcome} (its first run compiles it; "
              "rewrite the signatures with `python -m sphlab.precompile --record`)",
              file=sys.stderr)
    print(f"sphlab: {len(done) - len(skipped)} kernels ready "
          f"({outcomes.count('compiled')} compiled, {outcomes.count('cached')} loaded from "
          f"numba's cache, {len(skipped)} skipped) in {time.perf_counter() - t0:.1f} s "
          f"with {max(1, min(jobs, len(done)))} processes", file=sys.stderr)
    return EXIT_OK


def _scenarios(args) -> int:
    from sphlab.scenarios import get_scenario, scenario_names

    for name in scenario_names():
        print(f"{name:16s} {get_scenario(name).summary}")
    return EXIT_OK


def _keys(args) -> int:
    from sphlab.config import SimConfig, describe_keys
    from sphlab.scenarios import get_scenario, scenario_names

    if args.scenario not in scenario_names():
        print(f"sphlab: keys: --scenario: got {args.scenario!r}; expected one of "
              f"{sorted(scenario_names())}", file=sys.stderr)
        return EXIT_USAGE
    rows = describe_keys(SimConfig) + describe_keys(get_scenario(args.scenario).Params,
                                                   args.scenario)
    for key, default, text in rows:
        print(f"{key:28s} {default!s:18s} {text}")
    others = sorted(set(scenario_names()) - {args.scenario})
    print(f"# the keys of scenario {args.scenario}'s section; the other scenarios' with "
          f"--scenario NAME ({', '.join(others)})")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

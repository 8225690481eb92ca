"""Command line: sphlab run | info | snapshot | export | scenarios | keys.

Exit codes of sphlab run: 0 the run finished with status ok; 3 the run became
unstable (the file is written, with status = unstable); 2 bad config or usage (nothing
written); 1 any other error (nothing written); 130 interrupted (Ctrl-C) and 143
terminated (SIGTERM), nothing written.

Start-up: this module imports only the standard library at the top; every command
imports what it needs (numba, netCDF4, xarray, matplotlib) inside its own function, so
``sphlab --help``, ``keys``, ``scenarios`` and ``info`` never load numba or xarray.
The help texts are plain text (no markup), as argparse prints them verbatim.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from pathlib import Path

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNSTABLE = 0, 1, 2, 3
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143  # 128 + SIGINT, 128 + SIGTERM


def _parser() -> argparse.ArgumentParser:
    from sphlab import __version__

    ap = argparse.ArgumentParser(
        prog="sphlab", description="2D SPH simulations with CF netCDF run records.",
        epilog="Exit codes of run: 0 ok; 3 the run became unstable (file written, status = "
               "unstable); 2 bad config or usage; 1 other error; 130 interrupted; 143 "
               "terminated. Nothing is written on 1, 2, 130 or 143.")
    ap.add_argument("--version", action="version", version=f"sphlab {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run a simulation and write its netCDF run record")
    r.add_argument("config", nargs="?", help="YAML config (default: built-in defaults)")
    r.add_argument("-o", "--output", required=True, help="output netCDF file (run.nc)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (dotted for nested sections); repeatable")
    r.add_argument("--threads", type=int, default=None,
                   help="numba threads (default: NUMBA_NUM_THREADS or all cores)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    i = sub.add_parser("info", help="summarize a run record")
    i.add_argument("file")
    sn = sub.add_parser("snapshot", help="plot particles at chosen times (PNG or PDF)")
    sn.add_argument("file")
    sn.add_argument("-o", "--output", required=True, help="figure file (.png or .pdf)")
    sn.add_argument("--times", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0],
                    help="times (s); the nearest saved frames are shown")
    sn.add_argument("--color-by", choices=("fluid", "speed"), default="speed")
    ex = sub.add_parser("export", help="write a run record as VTK files for ParaView/VisIt",
                        description="Write one .vtu file per saved frame and a .pvd time "
                                    "series (open the .pvd in ParaView or VisIt).")
    ex.add_argument("file", help="run record (run.nc)")
    ex.add_argument("-o", "--output", required=True,
                    help="output directory (made if missing; existing files of the same "
                         "names are replaced)")
    sub.add_parser("scenarios", help="list the scenarios")
    k = sub.add_parser("keys", help="list every config key with its default and meaning")
    k.add_argument("--scenario", default="dam_break")
    return ap


class _Terminated(BaseException):
    """SIGTERM (a SLURM time limit, a cancelled Snakemake job) raised as an exception,
    so that the partial output is removed on the way out, as for Ctrl-C."""


def _raise_terminated(signum, frame):
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return {"run": _run, "info": _info, "scenarios": _scenarios, "keys": _keys,
                "snapshot": _snapshot, "export": _export}[args.command](args)
    except KeyboardInterrupt:
        print("sphlab: interrupted; no output written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Terminated:
        print("sphlab: terminated (SIGTERM); no output written", file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    from sphlab.config import ConfigError, load_config

    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as exc:
        print(f"sphlab: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"sphlab: cannot read config {args.config!r}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    out = args.output
    if os.path.isdir(out):
        print(f"sphlab: --output {out!r} is a directory; expected a file path", file=sys.stderr)
        return EXIT_USAGE
    if args.threads is not None:
        import numba

        if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
            print(f"sphlab: --threads: got {args.threads}; expected 1.."
                  f"{numba.config.NUMBA_NUM_THREADS}", file=sys.stderr)
            return EXIT_USAGE
        numba.set_num_threads(args.threads)

    from sphlab.runner import simulate
    from sphlab.simulation import text_progress

    progress, bar = None, None
    if not args.quiet:
        if sys.stderr.isatty():
            from tqdm import tqdm

            bar = tqdm(total=None, unit="step", desc="sphlab", dynamic_ncols=True)

            def progress(step, n_steps):
                bar.total = n_steps
                bar.n = step
                bar.refresh()
        else:
            progress = text_progress()
    try:
        result = simulate(cfg, out, progress=progress,
                          command="sphlab " + " ".join(sys.argv[1:]))
    except ConfigError as exc:
        print(f"sphlab: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"sphlab: cannot write {out!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        if bar is not None:
            bar.close()
    if result.status != "ok":
        print(f"sphlab: run UNSTABLE at step {result.step}: {result.reason}; "
              f"written to {out} (status = unstable)", file=sys.stderr)
        return EXIT_UNSTABLE
    if not args.quiet:
        print(f"sphlab: wrote {out} ({result.n_frames} frames, {result.wall_seconds:.1f} s)",
              file=sys.stderr)
    return EXIT_OK


def _info(args) -> int:
    from sphlab.io import summarize

    if not os.path.isfile(args.file):
        print(f"sphlab: info: no such file {args.file!r}", file=sys.stderr)
        return EXIT_USAGE
    try:
        print(summarize(args.file))
    except (OSError, KeyError, ValueError) as exc:
        print(f"sphlab: info: {args.file!r} is not a sphlab run record ({exc})", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK


def _snapshot(args) -> int:
    from sphlab.io import open_run, write_atomically
    from sphlab.plotting import plot_snapshots

    if not os.path.isfile(args.file):
        print(f"sphlab: snapshot: no such file {args.file!r}", file=sys.stderr)
        return EXIT_USAGE
    if not args.output.lower().endswith((".png", ".pdf")):
        print(f"sphlab: snapshot: --output {args.output!r}; expected a .png or .pdf path",
              file=sys.stderr)
        return EXIT_USAGE
    bad = [t for t in args.times if not (math.isfinite(t) and t >= 0)]
    if bad:
        print(f"sphlab: snapshot: --times: got {bad[0]}; expected finite times >= 0 (s)",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        ds_ctx = open_run(args.file)
    except (OSError, ValueError, KeyError) as exc:
        print(f"sphlab: snapshot: {args.file!r} is not a sphlab run record ({exc})",
              file=sys.stderr)
        return EXIT_ERROR
    with ds_ctx as ds:
        missing = sorted({"x", "y", "u", "v", "fluid", "time"} - set(ds.variables))
        if missing or "domain" not in ds.attrs:
            print(f"sphlab: snapshot: {args.file!r} is not a sphlab run record (it lacks "
                  f"{missing or ['the domain attribute']})", file=sys.stderr)
            return EXIT_ERROR
        t_last = float(ds["time"].values[-1]) if ds.sizes.get("time") else 0.0
        for t in args.times:
            if t > t_last:
                print(f"sphlab: snapshot: t = {t:g} s is after the last saved frame "
                      f"(t = {t_last:g} s); that frame is shown", file=sys.stderr)
        # written next to the target, then renamed: never a half-written figure
        write_atomically(args.output, lambda tmp: plot_snapshots(
            ds, args.times, tmp, color_by=args.color_by), suffix=Path(args.output).suffix)
    return EXIT_OK


def _export(args) -> int:
    from sphlab.export import ExportError, export_vtk

    if not os.path.isfile(args.file):
        print(f"sphlab: export: no such file {args.file!r}", file=sys.stderr)
        return EXIT_USAGE
    try:
        pvd = export_vtk(args.file, args.output)
    except ExportError as exc:
        print(f"sphlab: export: {exc}", file=sys.stderr)
        return EXIT_USAGE if exc.usage else EXIT_ERROR
    except OSError as exc:
        print(f"sphlab: export: cannot write {args.output!r}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    print(f"sphlab: wrote {pvd} (open it in ParaView or VisIt)", file=sys.stderr)
    return EXIT_OK


def _scenarios(args) -> int:
    from sphlab.scenarios import get_scenario, scenario_names

    for name in scenario_names():
        doc = (get_scenario(name).__doc__ or "").strip().splitlines()[0]
        print(f"{name:16s} {doc}")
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
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

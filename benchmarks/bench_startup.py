"""Start-up of whole `sphlab` commands: this checkout against another, interleaved.

    python benchmarks/bench_startup.py [--base /path/to/old/src] [--runs 7]

Times (wall, whole process) a near-empty `sphlab run` (100 particles, t_end = 0.01 s,
--quiet) handed to a warm server (SPHLAB_SERVER=auto, the default, with a server directory
of its own) and in its own process (SPHLAB_SERVER=off), `import sphlab.cli`, `sphlab
keys`, `--help` and `--version`, with PYTHONPATH set to this checkout's src and, if
given, to --base (e.g. a `git worktree add /tmp/base d092b14` checkout's src; code
without the server runs every run in its own process), in interleaved rounds; reports
medians and minima of the wall time and of the CPU time (user + sys of the command's own
process: for a served run, the client's), the CPU model and the load average. Untimed
runs first fill numba's cache and start the server (start-up "after the first run");
each src's byte code is compiled before (benchmarks/fresh_bytecode.py).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fresh_bytecode import compile_sources

ROOT = Path(__file__).resolve().parents[1]
RUN = ["-m", "sphlab", "run", "-o", "{out}", "--set", "particles.n_particles=100", "--set",
       "time.t_end=0.01", "--quiet"]
SERVED, OWN = {"SPHLAB_SERVER": "auto"}, {"SPHLAB_SERVER": "off"}
COMMANDS = {"near-empty run, served": (RUN, SERVED),
            "near-empty run, own process": (RUN, OWN),
            "import sphlab.cli": (["-c", "import sphlab.cli"], OWN),
            "sphlab keys": (["-m", "sphlab", "keys"], OWN),
            "sphlab --help": (["-m", "sphlab", "--help"], OWN),
            "sphlab --version": (["-m", "sphlab", "--version"], OWN)}


def wall(src: str, args: list[str], out: str, extra: dict) -> tuple[float, float]:
    """(wall, CPU = user + sys) seconds of one whole command."""
    env = {**os.environ, "PYTHONPATH": src, **extra}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *[a.format(out=out) for a in args]], env=env,
                            stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    el = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{args} failed")
    return el, usage.ru_utime + usage.ru_stime


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=None, help="src directory of the code to compare with")
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "src"))
    from sphlab.calibrate import machine_name

    srcs = {"this": str(ROOT / "src")}
    if args.base:
        srcs["base"] = args.base
    for src in srcs.values():  # start-up without compiling sphlab's modules
        compile_sources(src)
    times = {(s, c): [] for s in srcs for c in COMMANDS}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "x.nc")
        SERVED["SPHLAB_SERVER_DIR"] = str(Path(tmp) / "servers")
        try:
            for src in srcs.values():  # fill the caches, start the server
                wall(src, RUN, out, SERVED)
            deadline = time.monotonic() + 120
            while not list((Path(tmp) / "servers").glob("*.sock")):
                if time.monotonic() > deadline:
                    raise RuntimeError("no server started within 120 s")
                time.sleep(0.1)
            for _ in range(args.runs):
                for c, (cmd, extra) in COMMANDS.items():
                    for s, src in srcs.items():
                        times[s, c].append(wall(src, cmd, out, extra))
            served = sum(" exit 0 " in line for p in (Path(tmp) / "servers").glob("*.log")
                         for line in p.read_text().splitlines())
        finally:
            subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"],
                           env={**os.environ, "PYTHONPATH": srcs["this"], **SERVED},
                           stdout=subprocess.DEVNULL)
    load1 = os.getloadavg()
    print(f"CPU: {machine_name()}; load average before {load0[0]:.2f}, after {load1[0]:.2f}; "
          f"{args.runs} interleaved runs; {served} runs served")
    for (s, c), t in times.items():
        w = [a for a, _ in t]
        cpu = [b for _, b in t]
        print(f"{c:18s} {s:5s} wall median {statistics.median(w):6.3f} s min {min(w):6.3f} s;"
              f" CPU median {statistics.median(cpu):6.3f} s min {min(cpu):6.3f} s ({srcs[s]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Whole commands, side by side: PySPH's own 2D dam break against sphlab on the same tank.

    python benchmarks/bench_pysph.py --pysph-venv /work/pysph-venv [--rounds 3]
        [--sphlab-n 2200 1000] [--out benchmarks/results]

Optional, not a CI step: PySPH 1.0b2 builds from source (Cython + C++, 5-11 minutes on
2 cores) and lives in its own virtual environment outside the repository, e.g.::

    python3 -m venv /work/pysph-venv
    /work/pysph-venv/bin/pip install "numpy<2.3" cython mako setuptools wheel cyarray \\
        compyle pytools beaker h5py matplotlib  # matplotlib: the example's post-processing
    /work/pysph-venv/bin/pip install --no-build-isolation pysph==1.0b2

What is timed is each whole command, start-up included, in interleaved rounds (best of
each; the machine is shared). sphlab's commands are timed twice: each in a process of its
own (SPHLAB_SERVER=off: numba imported and the kernels loaded by the command itself) and
handed to a warm server (SPHLAB_SERVER=auto with a server directory of its own, started
by an untimed first run: what a user's command gets after the first run on a machine).
The server's log must show every timed run served, or the benchmark fails. sphlab's byte
code is compiled first (benchmarks/fresh_bytecode.py), as for the tests and the study.

- PySPH: ``pysph run dam_break_2d --openmp --tf 0.7`` (its example as shipped: a 1 m x
  2 m column, dx = 0.03, in a 4 m x 4 m tank of 4 layers of boundary particles).
- sphlab: ``python -m sphlab run config/scenarios/dam_break.yaml`` on the same tank
  (domain 4 m x 4 m) and column (1 m x 2 m in the corner) to the same final time, kappa =
  5000 (sound speed 71 m/s, 8x the surge speed 2 sqrt(2 g a)), default h and dt, at each
  N of --sphlab-n.

Both codes' fronts are measured the same way (sphlab.analysis.front_position on the
fluid particles: the first contiguous run of 2-spacing cells along the floor from the back
wall x = 0), scaled as Martin & Moyce (1952) Table 2 (a = 1 m: T = t sqrt(2 g / a), Z =
x_front / a) and compared with the table (RMS of Z at the table's T inside the run, raw and
with the gate-delay shift +0.175 in T). Writes pysph_<cpu>.md/.csv and the figure
pysph_front_<cpu>.png into --out (one set per CPU: sphlab.calibrate.machine_slug).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fresh_bytecode import compile_sources

ROOT = Path(__file__).resolve().parents[1]
TF = 0.7  # s, PySPH's --tf of the comparison
A = 1.0  # m, column width (Martin & Moyce's a)
G = 9.81

SPHLAB_SETS = ["domain.xmin=0.0", "domain.xmax=4.0", "domain.ymin=0.0", "domain.ymax=4.0",
               "dam_break.width=1.0", "dam_break.height=2.0", "physics.kappa=5000",
               f"time.t_end={TF}"]

# Run inside PySPH's venv: every output file's time, iteration and fluid positions.
_DUMP = r"""
import glob, json, os, sys
import numpy as np
from pysph.solver.utils import load
out = sys.argv[1]
files = [f for f in glob.glob(os.path.join(out, "dam_break_2d_*.*"))
         if f.endswith((".hdf5", ".npz")) and f.rsplit("_", 1)[1].split(".")[0].isdigit()]
files.sort(key=lambda f: int(f.rsplit("_", 1)[1].split(".")[0]))
t, count, xs, ys = [], [], [], []
for f in files:
    d = load(f)
    fl = d["arrays"]["fluid"]
    t.append(float(d["solver_data"]["t"])); count.append(int(d["solver_data"]["count"]))
    xs.append(np.array(fl.x, copy=True)); ys.append(np.array(fl.y, copy=True))  # views die with d
n_b = len(load(files[0])["arrays"]["boundary"].x)
np.savez(sys.argv[2], t=np.array(t), count=np.array(count), x=np.array(xs), y=np.array(ys),
         n_boundary=n_b)
"""


def machine() -> tuple[str, str]:
    """(the CPU's model and the CPU LLVM compiles for, its file-name slug)."""
    sys.path.insert(0, str(ROOT / "src"))
    from sphlab.calibrate import machine_name, machine_slug

    return machine_name(), machine_slug()


def timed(cmd, cwd, env=None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}")
    return wall


def run_pysph(venv: Path, work: Path) -> float:
    out = work / "pysph_out"
    shutil.rmtree(out, ignore_errors=True)
    return timed([str(venv / "bin" / "pysph"), "run", "dam_break_2d", "--openmp", "--tf",
                  str(TF), "-d", str(out)], cwd=work)


def pysph_fronts(venv: Path, work: Path):
    dump = work / "pysph_frames.npz"
    subprocess.run([str(venv / "bin" / "python"), "-c", _DUMP, str(work / "pysph_out"),
                    str(dump)], check=True)
    d = np.load(dump)
    return d


def sphlab_cmd(n: int, out: Path, save_every: int) -> list[str]:
    sets = [*SPHLAB_SETS, f"particles.n_particles={n}", f"time.save_every={save_every}"]
    return [sys.executable, "-m", "sphlab", "run", str(ROOT / "config/scenarios/dam_break.yaml"),
            "-o", str(out), "--quiet", *[a for s in sets for a in ("--set", s)]]


def front(x, y, t, spacing):
    """x_front(t) (m) with sphlab's own measure, from (particle, time) positions."""
    import xarray as xr

    from sphlab.analysis import front_position

    n = x.shape[0]
    ds = xr.Dataset({"x": (("particle", "time"), x), "y": (("particle", "time"), y),
                     "fixed": ("particle", np.zeros(n, dtype=np.int8))},
                    coords={"time": t}, attrs={"domain": [0.0, 4.0, 0.0, 4.0],
                                               "spacing": spacing})
    return front_position(ds).values


def compare(t, xf):
    from sphlab.analysis import compare_with_experiment, read_experiment

    surge = read_experiment(ROOT / "data/martin_moyce_1952_surge_table2.csv")
    T = np.asarray(t) * math.sqrt(2 * G / A)
    Z = np.asarray(xf) / A
    raw = compare_with_experiment(T, Z, surge["T"], surge["Z"])
    shifted = compare_with_experiment(T, Z, surge["T"], surge["Z"], 0.175)
    return T, Z, raw, shifted, surge


def _timed_rounds(args, venv: Path, work: Path, envs: dict) -> dict:
    """Best wall time of each whole command over interleaved rounds: PySPH, then each
    sphlab N in its own process and served. The untimed first runs compile PySPH's
    generated code, fill numba's cache, start the server and count each N's steps."""
    import netCDF4

    run_pysph(venv, work)
    plans = {}
    for n in args.sphlab_n:
        probe = work / f"probe_{n}.nc"
        timed(sphlab_cmd(n, probe, 10**9), work, envs["own"])
        with netCDF4.Dataset(probe) as ds:
            n_steps = int(ds.n_steps)
        plans[n] = (n_steps, max(1, n_steps // 70))  # ~70 frames for the front curve
    timed(sphlab_cmd(args.sphlab_n[0], work / "probe_server.nc", 10**9), work,
          envs["served"])
    deadline = time.monotonic() + 120
    while not list((work / "servers").glob("*.sock")):
        if time.monotonic() > deadline:
            raise SystemExit("bench_pysph: no sphlab server started within 120 s")
        time.sleep(0.1)
    best = {"pysph": math.inf, **{(n, e): math.inf for n in args.sphlab_n for e in envs}}
    for r in range(args.rounds):
        best["pysph"] = min(best["pysph"], run_pysph(venv, work))
        for n in args.sphlab_n:
            for e, env in envs.items():
                out = work / f"s{n}_{e}.nc"
                best[n, e] = min(best[n, e], timed(sphlab_cmd(n, out, plans[n][1]), work, env))
        print(f"round {r + 1}: best so far (s) {best}; load {os.getloadavg()}", flush=True)
    import xarray as xr

    for n in args.sphlab_n:  # the two ways must give the same positions, bit for bit
        with xr.open_dataset(work / f"s{n}_own.nc", decode_times=False) as a, \
                xr.open_dataset(work / f"s{n}_served.nc", decode_times=False) as b:
            for name in ("x", "y", "u", "v", "rho"):
                if not np.array_equal(a[name].values, b[name].values, equal_nan=True):
                    raise SystemExit(f"bench_pysph: N = {n}: '{name}' differs between the "
                                     "run in its own process and the served run")
        os.replace(work / f"s{n}_own.nc", work / f"s{n}.nc")
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pysph-venv", default="/work/pysph-venv")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sphlab-n", type=int, nargs="+", default=[2200])
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args(argv)
    venv = Path(args.pysph_venv)
    if not (venv / "bin" / "pysph").exists():
        print(f"no PySPH in {venv} (see this script's docstring to install it)")
        return 1
    model, slug = machine()
    compile_sources(ROOT / "src")  # start-up without compiling sphlab's modules
    with open("/proc/loadavg") as f:
        load_before = f.read().split()[:3]
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    threads = {"NUMBA_NUM_THREADS": str(args.threads), "OMP_NUM_THREADS": str(args.threads)}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        base = {**os.environ, "PYTHONPATH": str(ROOT / "src"), **threads}
        envs = {"own": {**base, "SPHLAB_SERVER": "off"},  # start-up in the command itself
                "served": {**base, "SPHLAB_SERVER": "auto",
                           "SPHLAB_SERVER_DIR": str(work / "servers")}}
        try:
            best = _timed_rounds(args, venv, work, envs)
        finally:
            subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"],
                           env=envs["served"], stdout=subprocess.DEVNULL)
        served = sum(" exit 0 " in line for p in (work / "servers").glob("*.log")
                     for line in p.read_text().splitlines())
        n_timed = args.rounds * len(args.sphlab_n)
        if served < n_timed:
            raise SystemExit(f"bench_pysph: the server's log shows {served} runs served, "
                             f"fewer than the {n_timed} timed as served")
        with open("/proc/loadavg") as f:
            load_after = f.read().split()[:3]
        d = pysph_fronts(venv, work)
        p_xf = front(d["x"].T, d["y"].T, d["t"], 0.03)
        results = {"pysph": {"wall_s": best["pysph"], "served_s": None,
                             "steps": int(d["count"][-1]),
                             "particles": int(d["x"].shape[1] + d["n_boundary"]),
                             "fluid": int(d["x"].shape[1]), "curve": compare(d["t"], p_xf)}}
        import xarray as xr

        for n in args.sphlab_n:
            with xr.open_dataset(work / f"s{n}.nc", decode_times=False) as ds:
                ds = ds.load()
            xf = front(ds["x"].values, ds["y"].values, ds["time"].values,
                       float(ds.attrs["spacing"]))
            results[n] = {"wall_s": best[n, "own"], "served_s": best[n, "served"],
                          "steps": int(ds.attrs["n_steps"]),
                          "particles": int(ds.sizes["particle"]),
                          "fluid": int(ds.sizes["particle"]),
                          "curve": compare(ds["time"].values, xf)}
    rows = []
    lines = [f"# Whole commands: PySPH `dam_break_2d --openmp --tf {TF}` vs sphlab, same tank",
             "", f"CPU: {model}; {os.cpu_count()} cores; {args.threads} threads each; load "
             f"average before/after: {' '.join(load_before)} / {' '.join(load_after)}; best of "
             f"{args.rounds} interleaved rounds of each whole command (start-up included); "
             "sphlab's byte code compiled first (as scripts/bootstrap.sh does); sphlab in a process of its own and handed to a warm server (after the first "
             "run on a machine).", "",
             "| code | particles (fluid) | steps | wall time (s) | speed-up | wall time, served "
             "(s) | speed-up, served | RMS Z raw | RMS Z shifted +0.175 |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    t_pysph = results["pysph"]["wall_s"]
    for key, r in results.items():
        label = "PySPH 1.0b2 (WCSPH)" if key == "pysph" else f"sphlab N={key}"
        sp = t_pysph / r["wall_s"]
        served = r["served_s"]
        sp_served = None if served is None else t_pysph / served
        raw, shifted = r["curve"][2], r["curve"][3]
        lines.append(f"| {label} | {r['particles']} ({r['fluid']}) | {r['steps']} | "
                     f"{r['wall_s']:.2f} | {sp:.1f}x | "
                     + ("- | - | " if served is None else f"{served:.2f} | {sp_served:.1f}x | ")
                     + f"{raw['rms']:.3f} | {shifted['rms']:.3f} |")
        rows.append({"code": label, "particles": r["particles"], "fluid": r["fluid"],
                     "steps": r["steps"], "wall_s": r["wall_s"], "speedup": sp,
                     "served_wall_s": served, "served_speedup": sp_served,
                     "rms_Z_raw": raw["rms"], "rms_Z_shifted": shifted["rms"],
                     "n_points": raw["n"]})
    text = "\n".join(lines) + "\n"
    (out_dir / f"pysph_{slug}.md").write_text(text)
    (out_dir / f"pysph_{slug}.json").write_text(json.dumps(
        {"cpu": model, "load_before": load_before, "load_after": load_after, "rows": rows},
        indent=1) + "\n")
    print(text)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    surge = results["pysph"]["curve"][4]
    ax.plot(surge["T"], surge["Z"], "ko", ms=4, label="Martin & Moyce (1952), Table 2")
    colours = ["#D55E00", "#0072B2", "#009E73", "#CC79A7", "#56B4E9"]
    for (key, r), c in zip(results.items(), colours, strict=False):
        T, Z, raw = r["curve"][:3]
        label = ("PySPH" if key == "pysph" else f"sphlab N={key}") + \
            f" ({r['wall_s']:.1f} s, RMS {raw['rms']:.3f})"
        ax.plot(T, Z, "-", color=c, label=label)
    ax.set_xlabel(r"$T = t\,\sqrt{2g/a}$ (1)")
    ax.set_ylabel(r"$Z = x_\mathrm{front}/a$ (1)")
    ax.set_title(f"Dam break, a = {A:g} m, 4 m x 4 m tank, t = 0..{TF} s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / f"pysph_front_{slug}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Particle-steps per second of the dam break: sphlab (numba) vs a vectorised baseline.

    python benchmarks/bench_step.py [--sizes 2500 10000 40000 160000] [--out benchmarks/results]
        [--geometry unit_box martin_moyce] [--jitter-above 200000] [--baseline-max 200000]

For each N (the dam break at the default h, N particles), in the same process and run:
sphlab's step loop with all cores and with one thread, and the numpy/scipy (cKDTree)
baseline of benchmarks/baseline.py, each started from the same state: the dam break at
t = 0.25 s (--warm-time), when the surge runs along the floor. (The first steps of a run,
while the particles still sit on their lattice, are faster for sphlab: its neighbour
tests are then predictable. Measuring there would flatter it.) The three are measured in
interleaved rounds and the best of each is kept, so a slow spell of the (shared, noisy)
machine hits all of them alike. The baseline's first step is checked against sphlab's.
Geometries (--geometry): ``unit_box``, the dam break of the unit box (a 0.5 m x 0.8 m
column, about 1.5 bins per particle), and ``martin_moyce``, the study's validation case
(domain 1 m x 0.4 m, a 0.1 m x 0.2 m column: about 12 bins per particle, most of them
empty), so that a cost in the number of bins rather than in N shows.

Sizes above --jitter-above start from the initial lattice with every particle moved by up
to a quarter spacing (seeded) instead of the warmed-up state (warming 1M particles to
t = 0.25 s would take most of an hour); above --baseline-max the baseline is skipped.
Writes step_speed_<cpu>.csv/.md/.png (one set per CPU: its model and the CPU LLVM
compiles for, e.g. amd_epyc_znver5; with them, the flags
and load average in the .md); also measures the peak memory of a full `sphlab run`
(frames streamed to disk) at the largest N of each geometry.

    python benchmarks/bench_step.py --density [--sizes 10000 40000] [--rounds 10]

compares the two density formulations (``physics.density``: seed, number_density) instead:
the same loop from the same warmed state, in interleaved rounds (the order alternating
each round), best of each; writes density_speed.md with the CPU model.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import sphlab
from sphlab.limits import Limits
from sphlab.plan import make_plan
from sphlab.simulation import initial_state, run

sys.path.insert(0, str(Path(__file__).parent))
import baseline  # noqa: E402

GEOMETRIES = {
    "unit_box": [],
    "martin_moyce": ["domain.xmax=1.0", "domain.ymax=0.4", "dam_break.width=0.1",
                     "dam_break.height=0.2", "physics.kappa=1000.0"],
}
# the warm-up time of each geometry, times --warm-time: the 0.1 m column's surge is as far
# along (T = t sqrt(2 g / a) = 0.7) after a fifth of the unit box's 0.25 s
WARM_SCALE = {"unit_box": 1.0, "martin_moyce": 0.2}


def _cfg(n, extra=()):
    return sphlab.load_config(None, [f"particles.n_particles={n}", *extra])


def _box(cfg):
    d = cfg.domain
    return (d.xmin, d.xmax, d.ymin, d.ymax)


def _from(cfg, s, **time_keys):
    """(plan, state) of cfg with time keys replaced, starting from the warmed state s."""
    plan = make_plan(sphlab.config_from_dict({**cfg.to_dict(), "time": {
        **cfg.to_dict()["time"], "dt": s.dt, **time_keys}}))
    st = initial_state(plan)
    for name in ("x", "y", "u", "v"):  # start from the warmed-up state
        getattr(st.particles, name)[:] = getattr(s.particles, name)
    return plan, st


def sphlab_rate(cfg, s, n_steps, threads):
    numba.set_num_threads(threads)
    plan, st = _from(cfg, s, t_end=n_steps * s.dt)
    t0 = time.perf_counter()
    res = run(plan, None, state=st)
    el = time.perf_counter() - t0
    assert res.status == "ok", res.reason
    return len(st.particles) * plan.n_steps / el


def baseline_rate(cfg, s, n_steps):
    p = s.particles
    x, y, u, v = p.x.copy(), p.y.copy(), p.u.copy(), p.v.copy()
    args = (p.mass, p.rho0, s.h, cfg.physics.kappa, cfg.physics.mu, cfg.physics.gravity,
            cfg.walls.beta, s.dt, _box(cfg))
    t0 = time.perf_counter()
    for _ in range(n_steps):
        x, y, u, v, _rho = baseline.step(x, y, u, v, *args)
    return len(p) * n_steps / (time.perf_counter() - t0)


def check_agreement(cfg, s):
    """The baseline and sphlab give the same next state (relative 1e-10)."""
    p = s.particles
    bx = baseline.step(p.x.copy(), p.y.copy(), p.u.copy(), p.v.copy(), p.mass, p.rho0, s.h,
                       cfg.physics.kappa, cfg.physics.mu, cfg.physics.gravity, cfg.walls.beta,
                       s.dt, _box(cfg))
    plan, st = _from(cfg, s, t_end=s.dt, save_every=1)
    run(plan, None, state=st)
    q = st.particles.in_id_order()
    err = max(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
              for a, b in ((q.x, bx[0]), (q.y, bx[1]), (q.u, bx[2]), (q.v, bx[3])))
    return err


def warmed_state(n, warm_time, extra=(), jitter=False):
    """The dam break of about n particles run to t = warm_time (s), past the lattice
    start-up: a moving, disordered fluid, as in most of a real run. jitter: instead, the
    initial lattice with each particle moved by up to a quarter spacing (one step run)."""
    cfg = _cfg(n, extra)
    # only its dt is used: the default t_end's record would pass the output limit at 1M
    plan0 = make_plan(cfg, limits=Limits(max_output=math.inf, check_disk=False))
    dt = plan0.dt
    warm_steps = 1 if jitter else max(1, round(warm_time / dt))
    cfg_w = sphlab.config_from_dict({**cfg.to_dict(), "time": {
        **cfg.to_dict()["time"], "t_end": warm_steps * dt, "dt": dt}})
    plan = make_plan(cfg_w)
    state = initial_state(plan)
    if jitter:
        rng = np.random.default_rng(15)
        p = state.particles
        for name in ("x", "y"):
            getattr(p, name)[:] += rng.uniform(-0.25, 0.25, len(p)) * plan.spacing
    run(plan, None, state=state)
    return cfg_w, SimpleNamespace(particles=state.particles.in_id_order(), h=plan.h,
                                  dt=plan.dt)


def peak_memory_mb(n, n_steps, out_dir, extra=(), save_every=5):
    """Peak RSS (MB) of a `sphlab run` subprocess streaming frames to a file."""
    path = Path(out_dir) / "mem_run.nc"
    cmd = [sys.executable, "-m", "sphlab", "run", "-o", str(path), "--quiet",
           "--set", f"particles.n_particles={n}", "--set", f"time.t_end={n_steps}e-5",
           "--set", "time.dt=1e-5", "--set", f"time.save_every={save_every}",
           *[a for e in extra for a in ("--set", e)]]
    # in its own process (no warm server), so that wait4 sees the run's memory
    proc = subprocess.Popen(cmd, env={**os.environ, "SPHLAB_SERVER": "off"})
    _, status, usage = os.wait4(proc.pid, 0)
    size = path.stat().st_size / 1e6 if path.exists() else float("nan")
    path.unlink(missing_ok=True)
    return usage.ru_maxrss / 1024, size, os.waitstatus_to_exitcode(status)


def machine() -> tuple[str, str, str]:
    """(CPU model and the CPU LLVM compiles for, its AVX2/AVX-512 flags, file-name slug:
    sphlab.calibrate.machine_name and machine_slug)."""
    from sphlab.calibrate import machine_name, machine_slug

    model = machine_name()
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = " ".join(sorted(w for w in line.split(":", 1)[1].split()
                                            if w.startswith(("avx2", "avx512f", "avx512vl",
                                                             "fma"))))
                    break
    except OSError:
        pass
    return model, flags, machine_slug()


def _wall_and_cpu_rates(cfg, s, n_steps, threads):
    """(wall, CPU) particle-steps per second of one measurement: on a machine shared with
    other work the CPU time of the process is the steadier of the two."""
    numba.set_num_threads(threads)
    plan, st = _from(cfg, s, t_end=n_steps * s.dt)
    w0, c0 = time.perf_counter(), time.process_time()
    res = run(plan, None, state=st)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    assert res.status == "ok", res.reason
    work = len(st.particles) * plan.n_steps
    return work / wall, work / cpu


def density_comparison(args, out: Path) -> int:
    """Step speed of physics.density = number_density against seed (see the docstring)."""
    threads = numba.config.NUMBA_NUM_THREADS
    forms = ("seed", "number_density")
    lines = [f"# sphlab step speed by density formulation (dam break), {threads} numba threads",
             "", f"CPU: {machine()[0]} ({os.cpu_count()} cores); sphlab {sphlab.__version__}; "
             f"numba {numba.__version__}. Particle-steps per second (psps) from the state at "
             f"t = {args.warm_time:g} s, {args.work:.3g} particle-steps per measurement, best "
             f"of {args.rounds} interleaved rounds (order alternating), same process; per "
             "wall second and per CPU second of the process (with other work on the machine "
             "the CPU figure is the steadier; with one thread it is the step's own cost).",
             "", "| N | seed (M psps, wall) | number_density (M psps, wall) | ratio (wall) | "
             "seed (M psps, CPU) | number_density (M psps, CPU) | ratio (CPU) |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for n in args.sizes:
        cfg, s = warmed_state(n, args.warm_time)
        cfgs = {f: sphlab.config_from_dict({**cfg.to_dict(), "physics": {
            **cfg.to_dict()["physics"], "density": f}}) for f in forms}
        steps = max(20, int(args.work / len(s.particles)))
        wall = dict.fromkeys(forms, 0.0)
        cpu = dict.fromkeys(forms, 0.0)
        for r in range(args.rounds):
            for f in (forms if r % 2 == 0 else forms[::-1]):
                w, c = _wall_and_cpu_rates(cfgs[f], s, steps, threads)
                wall[f], cpu[f] = max(wall[f], w), max(cpu[f], c)
        lines.append(f"| {len(s.particles)} | {wall['seed'] / 1e6:.2f} | "
                     f"{wall['number_density'] / 1e6:.2f} | "
                     f"{wall['number_density'] / wall['seed']:.3f} | {cpu['seed'] / 1e6:.2f} | "
                     f"{cpu['number_density'] / 1e6:.2f} | "
                     f"{cpu['number_density'] / cpu['seed']:.3f} |")
        print(lines[-1], flush=True)
    (out / "density_speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2500, 10000, 40000, 160000])
    ap.add_argument("--geometry", nargs="+", choices=list(GEOMETRIES), default=["unit_box"])
    ap.add_argument("--sparse-sizes", type=int, nargs="+", default=None,
                    help="sizes for martin_moyce (default: --sizes)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--work", type=float, default=1.6e7,
                    help="particle-steps per sphlab measurement (more = steadier)")
    ap.add_argument("--warm-time", type=float, default=0.25,
                    help="measure from the state at this time (s): the surge is under way")
    ap.add_argument("--jitter-above", type=int, default=200000,
                    help="larger N start from a jittered lattice instead of a warmed state")
    ap.add_argument("--baseline-max", type=int, default=200000,
                    help="no baseline above this N (it needs minutes and GBs there)")
    ap.add_argument("--mem-steps", type=int, default=100,
                    help="steps of the peak-memory run at the largest N (0: none)")
    ap.add_argument("--rounds", type=int, default=10,
                    help="interleaved rounds (sphlab, sphlab 1 thread, baseline); best of each")
    ap.add_argument("--density", action="store_true",
                    help="compare physics.density = seed and number_density instead")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.density:
        return density_comparison(args, out)
    threads = numba.config.NUMBA_NUM_THREADS
    model, flags, slug = machine()
    from sphlab.codepaths import forces_path
    from sphlab.neighbors import search_path

    path, forces = search_path(), forces_path()
    load0 = os.getloadavg()
    rows = []
    for geometry in args.geometry:
        extra = GEOMETRIES[geometry]
        sizes = args.sparse_sizes if geometry == "martin_moyce" and args.sparse_sizes \
            else args.sizes
        for n in sizes:
            jitter = n > args.jitter_above
            warm = args.warm_time * WARM_SCALE[geometry]
            cfg, s = warmed_state(n, warm, extra, jitter)
            n_actual = len(s.particles)
            plan = make_plan(cfg)
            bins_per_particle = plan.grid.n_bins / n_actual if hasattr(plan, "grid") else \
                float("nan")
            with_base = n <= args.baseline_max
            err = check_agreement(cfg, s) if with_base else float("nan")
            steps = max(20, int(args.work / n_actual))
            base_steps = max(3, int(args.work / 20 / n_actual))
            fast = one = base = 0.0
            for _ in range(args.rounds):  # interleaved, best of each: the speed drifts
                fast = max(fast, sphlab_rate(cfg, s, steps, threads))
                one = max(one, sphlab_rate(cfg, s, steps, 1))
                numba.set_num_threads(threads)
                if with_base:
                    base = max(base, baseline_rate(cfg, s, base_steps))
            base = base if with_base else float("nan")
            rows.append((geometry, n_actual, s.h, bins_per_particle, fast, one, base,
                         fast / base, err, "jittered lattice" if jitter else f"t = {warm:g} s"))
            print(f"{geometry} N={n_actual:7d} bins/particle {bins_per_particle:5.1f} sphlab "
                  f"{threads} thr {fast / 1e6:7.2f} M/s, 1 thr {one / 1e6:6.2f} M/s, baseline "
                  f"{base / 1e6:6.3f} M/s, x{fast / base:5.1f}, max rel diff {err:.1e}",
                  flush=True)
    load1 = os.getloadavg()
    mem = []
    if args.mem_steps:
        for geometry in args.geometry:
            mem_n = int(max(args.sizes if geometry != "martin_moyce" or not args.sparse_sizes
                            else args.sparse_sizes))
            mem.append((geometry, mem_n, *peak_memory_mb(mem_n, args.mem_steps, out,
                                                          GEOMETRIES[geometry],
                                                          max(1, args.mem_steps // 4))))
    ref = {}
    for r in rows:  # time per particle-step relative to the first N >= 9000 of the geometry
        if r[0] not in ref and r[1] >= 9000:
            ref[r[0]] = r[4]
    header = ("geometry,N,h_m,bins_per_particle,sphlab_psps,sphlab_1thread_psps,"
              "baseline_psps,speedup,first_step_rel_diff,start")
    csv = [header] + [f"{g},{n},{h:.6g},{b:.3g},{f:.4g},{o:.4g},{ba:.4g},{sp:.3g},{e:.2e},{st}"
                      for g, n, h, b, f, o, ba, sp, e, st in rows]
    (out / f"step_speed_{slug}.csv").write_text("\n".join(csv) + "\n")
    lines = [
        f"# sphlab step speed (dam break, default h = 1.3 x spacing), {threads} numba threads",
        "",
        f"CPU: **{model}** ({flags}); {os.cpu_count()} cores; search path `{path}`"
        f" (sphlab.neighbors.search_path), forces path `{forces}`"
        f" (sphlab.codepaths.forces_path); sphlab {sphlab.__version__}; numba"
        f" {numba.__version__}; load"
        f" average {load0[0]:.2f} before, {load1[0]:.2f} after."
        f" Particle-steps per second (psps), {args.work:.3g} particle-steps per measurement,"
        f" best of {args.rounds} interleaved rounds, same process.",
        "",
        "| geometry | N | h (m) | bins per particle | start | sphlab, all threads (M psps) |"
        " sphlab, 1 thread (M psps) | numpy/cKDTree baseline (M psps) | speed-up |"
        " time per particle-step vs N~10k | first-step rel. diff |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for g, n, h, b, fast, one, base, sp, err, st in rows:
        lines.append(f"| {g} | {int(n)} | {h:.4g} | {b:.1f} | {st} | {fast / 1e6:.2f} | "
                     f"{one / 1e6:.2f} | {base / 1e6:.3f} | {sp:.1f} | "
                     f"{ref.get(g, fast) / fast:.2f} | {err:.1e} |")
    for g, mem_n, mem_mb, file_mb, code in mem:
        lines += ["", f"Peak memory of `sphlab run` ({g}) at N = {mem_n} ({args.mem_steps} "
                  f"steps, frames streamed to a {file_mb:.1f} MB file): {mem_mb:.0f} MB "
                  f"(exit code {code})."]
    (out / f"step_speed_{slug}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.0), dpi=120)
    styles = {"unit_box": "-", "martin_moyce": "--"}
    for g in args.geometry:
        r = [row for row in rows if row[0] == g]
        n = np.array([row[1] for row in r], float)
        fast = np.array([row[4] for row in r])
        ax.loglog(n, fast, "o" + styles[g], color="#0072B2", label=f"sphlab {threads} thr, {g}")
        ax.loglog(n, [row[5] for row in r], "s" + styles[g], color="#56B4E9",
                  label=f"sphlab 1 thr, {g}")
        ax.loglog(n, [row[6] for row in r], "^" + styles[g], color="#D55E00",
                  label=f"numpy + cKDTree, {g}")
        bx.semilogx(n, 1e9 / fast, "o" + styles[g], color="#0072B2", label=g)
    ax.set_xlabel("number of particles N")
    ax.set_ylabel("particle-steps per second (s$^{-1}$)")
    ax.set_title(f"Dam-break step speed\n{model}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    bx.set_xlabel("number of particles N")
    bx.set_ylabel(f"time per particle-step, {threads} threads (ns)")
    bx.set_ylim(bottom=0)
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / f"step_speed_{slug}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

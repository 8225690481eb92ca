"""Particle-steps per second of the dam break: sphlab (numba) vs a vectorised baseline.

    python benchmarks/bench_step.py [--sizes 2500 10000 40000 160000] [--out benchmarks/results]

For each N (the dam break at the default h, N particles), in the same process and run:
sphlab's step loop with all cores and with one thread, and the numpy/scipy (cKDTree)
baseline of benchmarks/baseline.py, each started from the same state: the dam break at
t = 0.25 s (--warm-time), when the surge runs along the floor. (The first steps of a run,
while the particles still sit on their lattice, are faster for sphlab: its neighbour
tests are then predictable. Measuring there would flatter it.) The three are measured in
interleaved rounds and the best of each is kept, so a slow spell of the (shared, noisy)
machine hits all of them alike. The baseline's first step is checked against sphlab's.
Writes step_speed.csv, step_speed.md and step_speed.png; also measures the peak memory of
a full `sphlab run` (frames streamed to disk) at the largest N.

    python benchmarks/bench_step.py --density [--sizes 10000 40000] [--rounds 10]

compares the two density formulations (``physics.density``: seed, number_density) instead:
the same loop from the same warmed state, in interleaved rounds (the order alternating
each round), best of each; writes density_speed.md with the CPU model.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np

import sphlab
from sphlab.plan import make_plan
from sphlab.simulation import initial_state, run

sys.path.insert(0, str(Path(__file__).parent))
import baseline  # noqa: E402


def _cfg(n, extra=()):
    return sphlab.load_config(None, [f"particles.n_particles={n}", *extra])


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
            cfg.walls.beta, s.dt, (0.0, 1.0, 0.0, 1.0))
    t0 = time.perf_counter()
    for _ in range(n_steps):
        x, y, u, v, _rho = baseline.step(x, y, u, v, *args)
    return len(p) * n_steps / (time.perf_counter() - t0)


def check_agreement(cfg, s):
    """The baseline and sphlab give the same next state (relative 1e-10)."""
    p = s.particles
    bx = baseline.step(p.x.copy(), p.y.copy(), p.u.copy(), p.v.copy(), p.mass, p.rho0, s.h,
                       cfg.physics.kappa, cfg.physics.mu, cfg.physics.gravity, cfg.walls.beta,
                       s.dt, (0.0, 1.0, 0.0, 1.0))
    plan, st = _from(cfg, s, t_end=s.dt, save_every=1)
    run(plan, None, state=st)
    q = st.particles.in_id_order()
    err = max(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
              for a, b in ((q.x, bx[0]), (q.y, bx[1]), (q.u, bx[2]), (q.v, bx[3])))
    return err


def warmed_state(n, warm_time):
    """The dam break of about n particles run to t = warm_time (s), past the lattice
    start-up: a moving, disordered fluid, as in most of a real run."""
    cfg = _cfg(n)
    dt = make_plan(cfg).dt
    warm_steps = max(1, round(warm_time / dt))
    cfg_w = sphlab.config_from_dict({**cfg.to_dict(), "time": {
        **cfg.to_dict()["time"], "t_end": warm_steps * dt, "dt": dt}})
    plan = make_plan(cfg_w)
    state = initial_state(plan)
    run(plan, None, state=state)
    return cfg_w, SimpleNamespace(particles=state.particles.in_id_order(), h=plan.h,
                                  dt=plan.dt)


def peak_memory_mb(n, n_steps, out_dir):
    """Peak RSS (MB) of a `sphlab run` subprocess streaming frames to a file."""
    path = Path(out_dir) / "mem_run.nc"
    cmd = [sys.executable, "-m", "sphlab", "run", "-o", str(path), "--quiet",
           "--set", f"particles.n_particles={n}", "--set", f"time.t_end={n_steps}e-5",
           "--set", "time.dt=1e-5", "--set", "time.save_every=5"]
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    size = path.stat().st_size / 1e6 if path.exists() else float("nan")
    path.unlink(missing_ok=True)
    return usage.ru_maxrss / 1024, size, os.waitstatus_to_exitcode(status)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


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
             "", f"CPU: {cpu_model()} ({os.cpu_count()} cores); sphlab {sphlab.__version__}; "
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
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--work", type=float, default=1.6e7,
                    help="particle-steps per sphlab measurement (more = steadier)")
    ap.add_argument("--warm-time", type=float, default=0.25,
                    help="measure from the state at this time (s): the surge is under way")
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
    rows = []
    for n in args.sizes:
        cfg, s = warmed_state(n, args.warm_time)
        n_actual = len(s.particles)
        err = check_agreement(cfg, s)
        steps = max(20, int(args.work / n_actual))
        base_steps = max(3, int(args.work / 20 / n_actual))
        fast = one = base = 0.0
        for _ in range(args.rounds):  # interleaved, best of each: the machine's speed drifts
            fast = max(fast, sphlab_rate(cfg, s, steps, threads))
            one = max(one, sphlab_rate(cfg, s, steps, 1))
            numba.set_num_threads(threads)
            base = max(base, baseline_rate(cfg, s, base_steps))
        rows.append((n_actual, s.h, fast, one, base, fast / base, err))
        print(f"N={n_actual:7d} sphlab {threads} thr {fast / 1e6:7.2f} M/s, 1 thr "
              f"{one / 1e6:6.2f} M/s, baseline {base / 1e6:6.3f} M/s, x{fast / base:5.1f}, "
              f"max rel diff {err:.1e}", flush=True)
    rows = np.array(rows)
    ref = rows[rows[:, 0] >= 9000][0, 2] if np.any(rows[:, 0] >= 9000) else rows[0, 2]
    mem_n = int(max(args.sizes))
    mem_mb, file_mb, code = peak_memory_mb(mem_n, 200, out)
    header = "N,h_m,sphlab_psps,sphlab_1thread_psps,baseline_psps,speedup,first_step_rel_diff"
    np.savetxt(out / "step_speed.csv", rows, delimiter=",", header=header, comments="",
               fmt=["%d", "%.6g", "%.4g", "%.4g", "%.4g", "%.3g", "%.2e"])
    lines = [
        f"# sphlab step speed (dam break, default h = 1.3 x spacing), {threads} numba threads",
        "",
        f"Machine: {os.cpu_count()} cores; sphlab {sphlab.__version__}; numba {numba.__version__}."
        f" Particle-steps per second (psps) from the state at t = {args.warm_time:g} s,"
        f" {args.work:.3g} particle-steps per measurement, best of {args.rounds} interleaved"
        " rounds, same process.",
        "",
        "| N | h (m) | sphlab, all threads (M psps) | sphlab, 1 thread (M psps) | "
        "numpy/cKDTree baseline (M psps) | speed-up | time per particle-step vs N=10k |"
        " first-step rel. diff |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, h, fast, one, base, sp, err in rows:
        lines.append(f"| {int(n)} | {h:.4g} | {fast / 1e6:.2f} | {one / 1e6:.2f} | "
                     f"{base / 1e6:.3f} | {sp:.1f} | {ref / fast:.2f} | {err:.1e} |")
    lines += ["", f"Peak memory of `sphlab run` at N = {mem_n} (200 steps, a frame every 5 steps"
              f" streamed to a {file_mb:.0f} MB file): {mem_mb:.0f} MB (exit code {code})."]
    (out / "step_speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.loglog(rows[:, 0], rows[:, 2], "o-", color="#0072B2", label=f"sphlab ({threads} threads)")
    ax.loglog(rows[:, 0], rows[:, 3], "s--", color="#56B4E9", label="sphlab (1 thread)")
    ax.loglog(rows[:, 0], rows[:, 4], "^-", color="#D55E00", label="numpy + cKDTree baseline")
    ax.set_xlabel("number of particles N")
    ax.set_ylabel("particle-steps per second (s$^{-1}$)")
    ax.set_title("Dam-break step speed")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "step_speed.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Where a step's time goes: the phases of sphlab's own time loop, timed, on this CPU.

    python benchmarks/profile_step.py [--size 40000] [--steps 200] [--rounds 3]
        [--threads 1 2] [--out benchmarks/results]

Runs :func:`sphlab.simulation.run` itself (the loop is not copied; its steps taken one by
one, ``compiled=False``, the same kernels a compiled stretch calls) from the dam break at
t = 0.25 s (the moving state of benchmarks/bench_step.py), with each call the dam break's
loop makes wrapped in a timer: the bins and the sort (``NeighborSearch.sort``), putting
the particle arrays in bin order (``_reorder``), the search with the density
(``plan.density``), the per-particle factors and the density check, the forces
(``pair_forces``), the Euler step with the walls and checks (``plan.advance``), and the
energy check. What is left of the wall time is the loop's own Python (with the search's
set-up, once a run). Every figure is per step of the run, total / steps, as
benchmarks/bench_step.py counts them (the last frame's sort and search included). Rounds
alternate the thread counts; each figure is the median over the rounds. A wrapper adds
about a microsecond a call; a step at N = 40k takes milliseconds.
Writes step_profile_<cpu>.md (CPU model, load average, numba version) to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).parent))

import bench_step  # noqa: E402

import sphlab  # noqa: E402
from sphlab import simulation  # noqa: E402
from sphlab.codepaths import forces_path  # noqa: E402
from sphlab.neighbors import NeighborSearch, search_path  # noqa: E402

PHASES = ("sort", "reorder", "search + density", "factors + check", "forces",
          "advance + walls + checks", "energy check")
# the names of sphlab.simulation that a profile replaces by timed ones (and restores)
PATCHED = ("NeighborSearch", "_reorder", "_density_check", "pair_forces", "_energy_check")
OWN = "the loop's own Python"


def _timed(fn, phase, clock):
    def wrapper(*args, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kw)
        finally:
            clock[phase] += time.perf_counter() - t0
    return wrapper


class _TimedSearch(NeighborSearch):
    clock: dict = {}

    def sort(self, x, y):
        t0 = time.perf_counter()
        try:
            return super().sort(x, y)
        finally:
            self.clock["sort"] += time.perf_counter() - t0


def profile(cfg, s, n_steps: int, threads: int) -> tuple[dict, float]:
    """Seconds per step of each phase, and of the whole loop, for one run of n_steps
    (the loop's own Python: what the phases leave of it)."""
    plan, st = bench_step._from(cfg, s, t_end=n_steps * s.dt)
    clock = dict.fromkeys(PHASES, 0.0)
    plan = dataclasses.replace(plan, density=_timed(plan.density, "search + density", clock),
                               advance=_timed(plan.advance, "advance + walls + checks", clock))
    saved = {name: getattr(simulation, name) for name in PATCHED}
    _TimedSearch.clock = clock
    threads_before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        simulation.NeighborSearch = _TimedSearch
        simulation._reorder = _timed(saved["_reorder"], "reorder", clock)
        simulation._density_check = _timed(saved["_density_check"], "factors + check", clock)
        simulation.pair_forces = _timed(saved["pair_forces"], "forces", clock)
        simulation._energy_check = _timed(saved["_energy_check"], "energy check", clock)
        t0 = time.perf_counter()
        res = simulation.run(plan, None, state=st, compiled=False)  # each call timed
        wall = time.perf_counter() - t0
    finally:
        numba.set_num_threads(threads_before)
        for name, fn in saved.items():
            setattr(simulation, name, fn)
    if res.status != "ok":
        raise SystemExit(f"profile_step: the run ended {res.status}: {res.reason}")
    steps = plan.n_steps  # as bench_step counts them (the last frame's search included)
    phases = {k: v / steps for k, v in clock.items()}
    phases[OWN] = wall / steps - sum(phases.values())
    return phases, wall / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=40000, help="particles (about)")
    ap.add_argument("--steps", type=int, default=200, help="steps per profiled run")
    ap.add_argument("--rounds", type=int, default=3, help="rounds (each: every thread count)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--warm-time", type=float, default=0.25)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    for name, value, low in (("--size", args.size, 100), ("--steps", args.steps, 1),
                             ("--rounds", args.rounds, 1)):
        if value < low:
            ap.error(f"{name}: got {value}; expected at least {low}")
    if any(t < 1 or t > numba.config.NUMBA_NUM_THREADS for t in args.threads):
        ap.error(f"--threads: got {args.threads}; expected 1 .. "
                 f"{numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    model, _flags, slug = bench_step.machine()
    load0 = os.getloadavg()
    print(f"warming N = {args.size} to t = {args.warm_time:g} s ...", file=sys.stderr,
          flush=True)
    cfg, s = bench_step.warmed_state(args.size, args.warm_time)
    args.threads = list(dict.fromkeys(args.threads))  # each thread count once
    per = {t: {p: [] for p in (*PHASES, OWN, "loop")} for t in args.threads}
    for r in range(args.rounds):
        for t in (args.threads if r % 2 == 0 else args.threads[::-1]):
            phases, loop = profile(cfg, s, args.steps, t)
            for p, v in phases.items():
                per[t][p].append(v)
            per[t]["loop"].append(loop)
            print(f"round {r + 1}/{args.rounds}, {t} thread(s): {loop * 1e3:.3f} ms a step",
                  file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    n = len(s.particles)
    med = {t: {p: statistics.median(v) for p, v in d.items()} for t, d in per.items()}
    head = " | ".join(f"{t} thread{'s' if t > 1 else ''} (ms)" for t in args.threads)
    lines = [f"# Where a step goes: the dam break, N = {n}, from t = {args.warm_time:g} s",
             "", f"CPU: **{model}**; {os.cpu_count()} cores; search path `{search_path()}`, "
             f"forces path `{forces_path()}`; "
             f"sphlab {sphlab.__version__}; numba {numba.__version__}; load average "
             f"{load0[0]:.2f} before, {load1[0]:.2f} after. {args.steps} steps a run, "
             f"median of {args.rounds} rounds of each thread count (alternating order); "
             "ms per step.", "", f"| phase | {head} |",
             "|---|" + "---:|" * len(args.threads)]
    for p in (*PHASES, OWN):
        lines.append(f"| {p} | " + " | ".join(f"{med[t][p] * 1e3:.3f}" for t in args.threads)
                     + " |")
    lines.append("| **step** | " + " | ".join(
        f"**{med[t]['loop'] * 1e3:.3f}**" for t in args.threads) + " |")
    lines.append("| M particle-steps/s | " + " | ".join(
        f"{n / med[t]['loop'] / 1e6:.2f}" for t in args.threads) + " |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"step_profile_{slug}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The compiled stretches of steps (sphlab.steps.run_steps) against the loop's own steps:
the same frames, verdicts and counters, bit for bit, on every way a stretch can end."""

import inspect

import numba
import numpy as np
import pytest

import sphlab
from sphlab import simulation, steps
from sphlab.plan import make_plan
from sphlab.simulation import compiled_steps, run

TWO_FLUIDS = "fluids=[{name: light, rho0: 1000.0}, {name: heavy, rho0: 1500.0}]"
FIELDS = ("x", "y", "u", "v", "rho", "id", "mass", "fluid")


class Frames:
    def __init__(self):
        self.frames = []

    def write_frame(self, step, t, particles, g=None, flux=None):
        self.frames.append((step, t, g, flux, particles.copy()))


class Spy:
    """run_steps as the loop calls it, with the codes it returned. ``exact_fit``: it gets a
    buffer of lists no longer than its regions (so lists that grow need ENDED_GROW);
    ``short_table_at``: at that call it gets starts too short for the table of bins
    (table_sort fails, ENDED_REDO)."""

    def __init__(self, monkeypatch, exact_fit=False, short_table_at=None):
        self.codes, self.exact_fit, self.short_table_at = [], exact_fit, short_table_at
        real = steps.run_steps

        def spy(*args):
            args = list(args)
            if self.exact_fit:
                need = int(args[_ARG.index("region")][-1])
                if args[_ARG.index("gapped")].shape[0] > need:
                    args[_ARG.index("gapped")] = np.empty(need, dtype=np.uint32)
            if len(self.codes) == self.short_table_at:
                args[_ARG.index("bin_start")] = np.empty(4, dtype=np.int64)
            out = real(*args)
            self.codes.append(int(out[0]))
            return out

        monkeypatch.setattr(simulation, "run_steps", spy)


_ARG = list(inspect.signature(steps.run_steps.py_func).parameters)


def _plan(over, scenario="config/scenarios/dam_break.yaml"):
    return make_plan(sphlab.load_config(scenario, over))


def _both(plan, **kw):
    out = {}
    for compiled in (True, False):
        sink = Frames()
        result = run(plan, sink, compiled=compiled, **kw)
        out[compiled] = (result, sink.frames)
    return out


def _assert_same(out):
    (ra, fa), (rb, fb) = out[True], out[False]
    assert (ra.status, ra.step, ra.reason, ra.n_frames, ra.max_neighbors) == \
        (rb.status, rb.step, rb.reason, rb.n_frames, rb.max_neighbors)
    assert len(fa) == len(fb) > 1
    for a, b in zip(fa, fb):
        assert a[:4] == b[:4]
        for name in FIELDS:
            assert np.array_equal(getattr(a[4], name), getattr(b[4], name),
                                  equal_nan=True), (a[0], name)


@pytest.mark.parametrize("over", [
    [],  # one fluid: only x, y, u, v and id are reordered
    [TWO_FLUIDS, "physics.density=number_density", "dam_break.layout=top_bottom"],
    [TWO_FLUIDS, "dam_break.layout=side_by_side"],  # seed Eq. 2 over two masses
    ["domain={xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 0.4}", "dam_break.width=0.1",
     "dam_break.height=0.2"],  # sparse: the sort over the table of bins near the particles
    ["forcing.shake_amplitude=[3.0, 0.0]", "forcing.shake_frequency=2.0"],  # g(t)
    ["walls.beta=0.3", "time.save_every=7"],
], ids=["one_fluid", "number_density", "two_masses", "sparse_table", "shaken", "beta"])
def test_compiled_stretches_are_the_loops_steps(over, monkeypatch):
    plan = _plan(["particles.n_particles=600", "time.t_end=0.25", "time.save_every=20",
                  *over])
    assert compiled_steps(plan)
    spy = Spy(monkeypatch)
    out = _both(plan)
    _assert_same(out)
    assert out[True][0].status == "ok"
    assert steps.ENDED_AT_END in spy.codes and steps.ENDED_DENSITY in spy.codes


def test_a_real_table_that_grows(monkeypatch):
    """A search whose table of bins starts too small: the stretches hand the steps whose
    sort fails back to the loop, whose own sort grows the table (each time the particles
    spread past it), with the frames of the loop's own steps."""
    from sphlab.neighbors import NeighborSearch

    grown = []

    class Small(NeighborSearch):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            self.bin_start = np.empty(8, dtype=np.int64)

        def sort(self, x, y):
            before = self.bin_start.shape[0]
            order = super().sort(x, y)
            if self.bin_start.shape[0] > before:
                grown.append(self.bin_start.shape[0])
            return order

    plan = _plan(["domain={xmin: 0.0, xmax: 4.0, ymin: 0.0, ymax: 1.0}",
                  "dam_break.width=0.1", "dam_break.height=0.5",
                  "particles.n_particles=300", "time.t_end=0.6", "time.save_every=50"])
    monkeypatch.setattr(simulation, "NeighborSearch", Small)
    spy = Spy(monkeypatch)
    out = _both(plan)
    _assert_same(out)
    assert spy.codes.count(steps.ENDED_REDO) >= 2 and len(grown) >= 3


def test_a_table_that_must_grow(monkeypatch):
    """A table of bins that outgrows its starts (particles spreading over a sparse box):
    the stretch hands the step back (ENDED_REDO) and the loop grows the table."""
    plan = _plan(["domain={xmin: 0.0, xmax: 4.0, ymin: 0.0, ymax: 1.0}",
                  "dam_break.width=0.1", "dam_break.height=0.5",
                  "particles.n_particles=300", "time.t_end=0.3", "time.save_every=50"])
    assert compiled_steps(plan)
    spy = Spy(monkeypatch, short_table_at=5)
    _assert_same(_both(plan))
    assert spy.codes[5] == steps.ENDED_REDO
    assert spy.codes.count(steps.ENDED_REDO) == 1


@pytest.mark.parametrize("over, reasons, code", [
    (["physics.kappa=1e6", "time.dt=1e-3"], ("nonfinite", "outside", "cfl"),
     steps.ENDED_VIOLATION),  # blows up
    (["stability.max_density_ratio=1.05"], ("density",), steps.ENDED_REDO),
    (["particles.h_factor=1.8", "time.t_end=3.0"], ("energy",), steps.ENDED_REDO),
])
def test_unstable_runs_end_alike(over, reasons, code, monkeypatch):
    plan = _plan(["particles.n_particles=400", "time.t_end=0.5", "time.save_every=5",
                  *over])
    spy = Spy(monkeypatch)
    out = _both(plan)
    _assert_same(out)
    result = out[True][0]
    assert result.status == "unstable" and result.reason.startswith(reasons), result.reason
    assert spy.codes[-1] == code  # the last stretch handed the failing step back


def test_a_step_handed_back_with_lists_that_outgrew_their_buffer(monkeypatch):
    """A violation (or a fired check) ends a stretch right after a search whose next
    regions outgrew the lists' buffer: the buffer grows before the loop's own search
    (which relies on it and wrote past its end: a segmentation fault, now and then)."""
    from sphlab.neighbors import NeighborSearch

    builds = []

    class Checked(NeighborSearch):
        def build(self, *args, **kw):
            builds.append(self.region[-1] <= self.gapped.shape[0])
            return super().build(*args, **kw)

    monkeypatch.setattr(simulation, "NeighborSearch", Checked)
    plan = _plan(["particles.n_particles=1000", "particles.h_factor=2.2",
                  "time.dt=4.5e-3", "time.t_end=1.0", "time.save_every=1"])
    out = _both(plan)
    _assert_same(out)
    assert out[True][0].status == "unstable"
    assert builds and all(builds)


def test_progress_stops_and_energy_reference_alike():
    """The same progress calls, the same stop questions (a stop that counts them: at
    every step, a step handed back asked once) and the same energy reference."""
    for over in (["time.save_every=7"], ["physics.kappa=1e6", "time.dt=1e-3"],
                 ["stability.max_density_ratio=1.05"]):
        plan = _plan(["particles.n_particles=300", "time.t_end=0.3", *over])
        seen = {}
        for compiled in (True, False):
            calls, asked = [], []
            state = simulation.initial_state(plan)

            def stop():
                asked.append(state.step)
                return False

            result = run(plan, state=state, compiled=compiled,
                         progress=lambda k, n: calls.append(k), stop=stop)
            seen[compiled] = (result.status, result.step, result.reason,
                              result.max_neighbors, calls, asked, state.e0, state.step)
        assert seen[True] == seen[False], over
        assert seen[True][5] == list(range(len(seen[True][5])))  # each step's top, once
        if seen[True][0] == "ok":
            assert len(seen[True][4]) > 10


def test_checkpoints_between_stretches_resume_alike():
    """Checkpoints taken between compiled stretches are complete states: a run resumed
    from any of them ends as the uninterrupted one, frame for frame."""
    import copy
    from dataclasses import replace

    plan = replace(_plan(["particles.n_particles=300", "time.t_end=0.2",
                          "time.save_every=10"]), checkpoint_every=1e-9)
    taken = []

    class Flag:
        signal_driven = True

        def __call__(self):
            return False

    full = Frames()
    run(plan, full, stop=Flag(), checkpoint=lambda s, w: taken.append(copy.deepcopy(s)))
    assert len(taken) > 3 and taken[-1].step - taken[1].step > len(taken) - 2
    for s in (taken[1], taken[len(taken) // 2]):
        ref = [f for f in full.frames if f[0] >= s.step]
        tail = Frames()
        assert run(plan, tail, state=s).status == "ok"  # (s advances in place)
        assert [f[0] for f in tail.frames] == [f[0] for f in ref]
        for a, b in zip(tail.frames, ref):
            for name in FIELDS:
                assert np.array_equal(getattr(a[4], name), getattr(b[4], name)), name


def test_lists_that_outgrow_their_regions(monkeypatch):
    """With a buffer that only just holds the regions, a step whose lists grow ends the
    stretch (ENDED_GROW) and the loop grows the buffer; a first search that overflows its
    regions (many neighbours) is done again by the loop (ENDED_REDO)."""
    plan = _plan(["particles.n_particles=500", "particles.h_factor=2.6", "time.t_end=0.3",
                  "time.save_every=10"])
    spy = Spy(monkeypatch, exact_fit=True)
    _assert_same(_both(plan))
    assert steps.ENDED_GROW in spy.codes and steps.ENDED_REDO in spy.codes


def test_a_stop_that_is_asked_at_every_step(monkeypatch):
    """A stop callable is asked at the top of every step, compiled or not: the run stops
    at the step it says."""
    plan = _plan(["particles.n_particles=300", "time.t_end=0.2"])
    for k in (1, 13, 40):
        calls = []

        def stop():
            calls.append(1)
            return len(calls) > k

        result = run(plan, stop=stop)
        assert result.status == "stopped" and result.step == k


def test_a_signal_driven_stop_is_asked_between_stretches(monkeypatch):
    """A stop only a signal handler changes is asked at the top of each stretch; the state
    there is complete: resumed from it, the run ends as an uninterrupted one."""
    plan = _plan(["particles.n_particles=300", "time.t_end=0.2", "time.save_every=10"])

    class Flag:
        signal_driven = True

        def __init__(self, after):
            self.after, self.calls = after, 0

        def __call__(self):
            self.calls += 1
            return self.calls > self.after

    flag = Flag(3)
    first = run(plan, stop=flag)
    assert first.status == "stopped" and first.step > 3  # stretches of several steps
    state = simulation.initial_state(plan)
    assert run(plan, state=state, stop=Flag(3)).step == first.step
    done = Frames()
    assert run(plan, done, state=state).status == "ok"
    full = Frames()
    run(plan, full, compiled=False)
    tail = [f for f in full.frames if f[0] >= first.step]
    assert [f[0] for f in done.frames] == [f[0] for f in tail]
    for a, b in zip(done.frames, tail):
        for name in FIELDS:
            assert np.array_equal(getattr(a[4], name), getattr(b[4], name)), (a[0], name)


def test_compiled_stretches_for_one_and_two_threads():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba with at least 2 threads")
    plan = _plan(["particles.n_particles=1600", "time.t_end=0.2", "time.save_every=25"])
    frames = {}
    old = numba.get_num_threads()
    try:
        for t in (1, 2):
            numba.set_num_threads(t)
            sink = Frames()
            run(plan, sink)
            frames[t] = sink.frames
    finally:
        numba.set_num_threads(old)
    assert len(frames[1]) == len(frames[2]) > 2
    for a, b in zip(frames[1], frames[2]):
        for name in FIELDS:
            assert np.array_equal(getattr(a[4], name), getattr(b[4], name)), name


def test_plans_the_stretches_do_not_take():
    from sphlab.precompile import RECORD_CASES

    for case in ("circle", "jet", "tunnel", "balloon_obstacles_forcing"):
        plan = make_plan(sphlab.load_config(None, ["particles.n_particles=100",
                                                   *RECORD_CASES[case]]))
        assert not compiled_steps(plan), case
    plan = _plan(["obstacles=[{type: disc, x: 0.6, y: 0.1, r: 0.05}]",
                  "particles.n_particles=100"])
    assert not compiled_steps(plan)


def test_the_threading_layer_is_started_before_run_steps_can_load():
    """run_steps' cached code calls parallel kernels; numba records their reload hook
    (which starts the threading layer) only when it compiled them in the same process, so
    sphlab.steps starts the layer itself: loaded first in a fresh process (as a server's
    warm-up does) run_steps would otherwise abort the process in LLVM."""
    import subprocess
    import sys

    code = ("import sphlab.steps\n"
            "from numba.np.ufunc import parallel\n"
            "assert parallel._is_initialized, 'threading layer not started'\n"
            "from sphlab.startup import lean_cache_loads\n"
            "lean_cache_loads()\n"
            "from sphlab import precompile\n"
            "entry, = [e for e in precompile.read_signatures()\n"
            "          if e['kernel'] == 'sphlab.steps:run_steps']\n"
            "print(precompile.compile_one(entry['kernel'], entry['args'])[2])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] in ("cached", "compiled"), proc.stdout

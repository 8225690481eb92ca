"""Every scenario keeps the core's guarantee: bit-identical results for 1 and 2 threads."""

import numba
import numpy as np
import pytest

import sphlab
from sphlab.plan import make_plan
from sphlab.simulation import run

CASES = {
    "tunnel": ("config/scenarios/tunnel.yaml", ["particles.n_particles=600",
                                                 "particles.max_particles=900"]),
    "showcase": ("config/scenarios/showcase.yaml", ["particles.n_particles=600"]),
    "jet": ("config/scenarios/jet.yaml", ["particles.n_particles=400", "jet.rate=300",
                                          "particles.max_particles=700"]),
    "circle": ("config/scenarios/circle.yaml", ["particles.n_particles=400"]),
}


class Frames:
    def __init__(self):
        self.frames = []

    def write_frame(self, step, t, particles, g=None, flux=None, serial=None):
        self.frames.append((particles.copy(), (flux, None if serial is None else
                                               serial.copy())))


def _run(path, overrides, threads):
    cfg = sphlab.load_config(path, [*overrides, "time.t_end=0.3", "time.save_every=40"])
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        sink = Frames()
        result = run(make_plan(cfg), sink)
    finally:
        numba.set_num_threads(old)
    return result, sink.frames


@pytest.mark.parametrize("name", sorted(CASES))
def test_one_and_two_threads_bit_identical(name):
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba with at least 2 threads")
    path, overrides = CASES[name]
    r1, f1 = _run(path, overrides, 1)
    r2, f2 = _run(path, overrides, 2)
    assert (r1.status, r1.step) == (r2.status, r2.step)
    assert len(f1) == len(f2) > 2
    for (a, (fa, sa)), (b, (fb, sb)) in zip(f1, f2):
        assert fa == fb
        assert (sa is None) == (sb is None) == (name not in ("jet", "tunnel"))
        assert sa is None or np.array_equal(sa, sb)  # the particles' serial numbers
        for field in ("x", "y", "u", "v", "rho", "active"):
            assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field

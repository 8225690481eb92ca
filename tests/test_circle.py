import numpy as np
import pytest

import sphlab
from sphlab.boundaries.circle import count_outside, reflect_circle
from sphlab.integrate import semi_implicit_euler
from sphlab.plan import make_plan
from sphlab.simulation import run


def _reflect(x, y, u, v, r, beta):
    arrs = [np.array([a], float) for a in (x, y, u, v)]
    reflect_circle(*arrs, np.array([False]), r, beta)
    return [a[0] for a in arrs]


def test_circle_reflection_hand_computed():
    # radial crossing on the x axis: mirrored radial distance, normal velocity -beta
    x, y, u, v = _reflect(0.6, 0.0, 1.0, 0.3, 0.5, 0.5)
    assert (x, y, u, v) == pytest.approx((0.4, 0.0, -0.5, 0.3))
    # diagonal crossing: n = (1, 1)/sqrt 2
    r = 0.55
    x0 = y0 = r / np.sqrt(2)
    x, y, u, v = _reflect(x0, y0, 2.0, 0.0, 0.5, 1.0)
    assert np.hypot(x, y) == pytest.approx(0.45)
    assert (u, v) == pytest.approx((0.0, -2.0))  # v - 2 (v.n) n
    # inside: untouched
    assert _reflect(0.1, -0.2, 1.0, 1.0, 0.5, 0.3) == [0.1, -0.2, 1.0, 1.0]


def test_single_particle_keeps_its_kinetic_energy_with_beta_one():
    """beta = 1, no viscosity, no gravity: |v| is the same after every bounce."""
    x, y = np.array([0.1]), np.array([-0.05])
    u, v = np.array([3.0]), np.array([1.7])
    speed0 = np.hypot(u[0], v[0])
    fixed = np.array([False])
    zero = np.zeros(1)
    rho = np.ones(1)
    bounces = 0
    for _ in range(5000):
        semi_implicit_euler(x, y, u, v, zero, zero, rho, fixed, 1e-3)
        before = np.hypot(x[0], y[0])
        reflect_circle(x, y, u, v, fixed, 0.5, 1.0)
        bounces += before > 0.5
        assert np.hypot(x[0], y[0]) <= 0.5
        assert np.hypot(u[0], v[0]) == pytest.approx(speed0, rel=1e-12)
    assert bounces > 10


def test_sloshing_in_a_circle_never_leaves_the_disc():
    cfg = sphlab.load_config("config/scenarios/circle.yaml",
                             ["particles.n_particles=600", "time.t_end=1.0",
                              "time.save_every=20"])

    class Sink:
        def __init__(self):
            self.worst = 0.0
            self.n = 0

        def write_frame(self, step, t, p, g=None, flux=None):
            self.worst = max(self.worst, float(np.max(np.hypot(p.x, p.y))))
            self.n += 1
            assert count_outside(p.x, p.y, 0.5) == 0

    sink = Sink()
    result = run(make_plan(cfg), sink)
    assert result.status == "ok", result.reason
    assert sink.n > 5 and sink.worst <= 0.5


@pytest.mark.parametrize("override, key", [
    ("circle.r_max=-1", "circle.r_max"),
    ("circle.fill_level=0.7", "circle.fill_level"),
    ("circle.tilt=80", "circle.tilt"),
])
def test_bad_circle_config(override, key):
    with pytest.raises(sphlab.ConfigError) as err:
        sphlab.load_config("config/scenarios/circle.yaml", [override])
    assert err.value.path == key

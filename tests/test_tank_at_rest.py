"""A tank at rest (docs/tank_at_rest.md): a box-wide column of the dam-break scenario, 1 m x
0.4 m, N = 2,500 (spacing 12.7 mm), released from its lattice. At the default kappa and mu
its start-up motion dies away; with a stiffer fluid and a smaller mu the method gains
energy from the rest state, and the run's energy check stops it. Both pinned here, so a
change of the method's damping or of its energy balance shows."""

from pathlib import Path

import numpy as np

import sphlab
from sphlab.plan import make_plan
from sphlab.simulation import run

ROOT = Path(__file__).resolve().parents[1]
TANK = ["dam_break.width=1.0", "dam_break.height=0.4", "particles.n_particles=2500"]


class KineticEnergy:
    """A frame sink keeping (t, kinetic energy per unit depth, J m-1) of every frame."""

    def __init__(self):
        self.t, self.ke = [], []

    def write_frame(self, step, t, particles, g=None, flux=None):
        p = particles
        self.t.append(t)
        self.ke.append(0.5 * float(np.sum(p.mass * (p.u**2 + p.v**2))))


def _tank(*overrides):
    cfg = sphlab.load_config(str(ROOT / "config/scenarios/dam_break.yaml"), [*TANK, *overrides])
    sink = KineticEnergy()
    return run(make_plan(cfg), sink), np.array(sink.t), np.array(sink.ke)


def test_a_tank_at_rest_settles_at_the_default_kappa_and_mu():
    """kappa = 100, mu = 0.1: the lattice's start-up sets the fluid moving (KE peaks at
    71 J m-1 at t = 0.09 s, measured), then the motion decays: at 3 s under 3 % of the
    peak (measured 0.7 %) and falling over the last second."""
    result, t, ke = _tank("time.t_end=3.0", "time.save_every=100")
    assert result.status == "ok", result.reason
    peak = ke.max()
    assert peak > 10.0  # the start-up motion is there to decay
    assert ke[-1] < 0.03 * peak, (ke[-1], peak)
    assert ke[-1] < ke[np.searchsorted(t, 2.0)]


def test_a_stiff_tank_at_rest_with_little_viscosity_gains_energy_and_is_stopped():
    """kappa = 1000, mu = 0.01: the kinetic energy grows from the rest state until the
    total energy passes 1.5 x its initial value (measured at step 5,970, t = 0.68 s); the
    run says so instead of going on."""
    result, t, ke = _tank("physics.kappa=1000", "physics.mu=0.01", "time.t_end=2.0",
                          "time.save_every=200")
    assert result.status == "unstable" and result.reason.startswith("energy"), result
    assert t[-1] < 2.0
    assert ke[-1] > 2.0 * ke[np.searchsorted(t, 0.1)]

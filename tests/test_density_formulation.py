"""physics.density: the seed's Eq. 2 and the number-density form (Hu & Adams 2006).

The kernel against the all-pairs reference, the two forms against each other (equal
masses), the mass rule under both, a saved step recomputed, threads, the run record, and
the physics that tells them apart: a two-layer tank at rest (heavy below, 1:4)."""

import numba
import numpy as np
import pytest
import reference

import sphlab
from sphlab.grid import make_grid
from sphlab.neighbors import SEARCH_PATHS, NeighborSearch
from sphlab.plan import density_step, make_plan
from sphlab.simulation import run

TANK = "config/scenarios/dam_break.yaml"


def _two_fluids(heavy_first: bool, ratio: float, layout="top_bottom"):
    light, heavy = {"name": "light", "rho0": 1000.0}, {"name": "heavy", "rho0": 1000.0 * ratio}
    fluids = [heavy, light] if heavy_first else [light, heavy]
    return [f"fluids={fluids}".replace("'", '"'), f"dam_break.layout={layout}",
            "dam_break.width=1.0", "dam_break.height=0.5"]


class Frames:
    def __init__(self):
        self.frames = []

    def write_frame(self, step, t, particles, g=None, flux=None):
        self.frames.append((t, particles.copy()))


def _density_of(name, x, y, m, h, path=None):
    """rho of positions x, y (any order) by the run loop's density step ``name``."""
    n = x.size
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
    order = search.sort(x, y).copy()
    rho = np.empty(n)
    density_step(name, n)(search, x[order], y[order], m[order], rho)
    back = np.empty(n)
    back[order] = rho
    return back


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("path", SEARCH_PATHS)
def test_number_density_against_all_pairs_reference(seed, path):
    """rho_k = m_k [4/(pi h^2) + 4/(pi h^8) sum_j (h^2 - r^2)^3] from the loop's step equals
    the all-pairs reference to round-off, with masses spanning a factor 10 (two fluids),
    for every way the search takes its candidates (its paths)."""
    rng = np.random.default_rng(seed)
    h, n = 0.06, 900
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    m = np.where(rng.random(n) < 0.5, 1.0, 10.0) * rng.uniform(0.9, 1.1, n)
    got = _density_of("number_density", x, y, m, h, path)
    assert np.allclose(got, reference.number_density(x, y, m, h), rtol=1e-13, atol=0)
    # and it is not Eq. 2: with unequal masses the two differ
    assert not np.allclose(got, reference.density(x, y, m, h), rtol=1e-3)


def test_equal_masses_the_two_formulations_agree_to_round_off():
    rng = np.random.default_rng(11)
    h, n = 0.05, 1200
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    m = np.full(n, 0.37)
    seed = _density_of("seed", x, y, m, h)
    number = _density_of("number_density", x, y, m, h)
    assert np.allclose(seed, number, rtol=1e-14, atol=0)


@pytest.mark.parametrize("formulation", ["seed", "number_density"])
@pytest.mark.parametrize("layout, ratio", [("top_bottom", 4.0), ("side_by_side", 10.0),
                                            ("top_bottom", 1.0)])
def test_mean_initial_density_of_each_fluid_is_its_rho0(formulation, layout, ratio):
    """The normalize mass rule under either formulation: the mean initial density of each
    fluid equals its rho0 (the density the loop computes at step 0)."""
    cfg = sphlab.load_config(TANK, [*_two_fluids(False, ratio, layout), "time.t_end=1e-3",
                                    "particles.n_particles=900", "time.save_every=1",
                                    f"physics.density={formulation}"])
    plan = make_plan(cfg)
    sink = Frames()
    run(plan, sink)
    p = sink.frames[0][1]
    for f, rho0 in enumerate(plan.rho0_of_fluid):
        assert p.rho[p.fluid == f].mean() == pytest.approx(rho0, rel=1e-12)
    if formulation == "number_density":  # closed form: one mass per fluid, own rho0
        assert len(np.unique(p.mass[p.fluid == 1])) == 1


def test_saved_step_recomputed_with_the_reference():
    """A saved frame n+1 of a two-fluid number-density run follows from frame n by one
    step of the all-pairs reference (Eq. 2 in number-density form -> Eq. 3-8)."""
    cfg = sphlab.load_config(TANK, [*_two_fluids(False, 4.0, "side_by_side"),
                                    "particles.n_particles=400", "physics.density=number_density",
                                    "physics.kappa=1000", "time.t_end=0.05", "time.save_every=1"])
    plan = make_plan(cfg)
    sink = Frames()
    assert run(plan, sink).status == "ok"
    ph = cfg.physics
    for n in (0, len(sink.frames) // 2, len(sink.frames) - 2):
        (_, a), (_, b) = sink.frames[n], sink.frames[n + 1]
        x1, y1, u1, v1, rho_n = reference.step(
            a.x, a.y, a.u, a.v, a.mass, a.rho0, plan.h, ph.kappa, ph.mu, ph.gravity,
            cfg.walls.beta, plan.dt, plan.boundary.box, formulation="number_density")
        assert np.allclose(a.rho, rho_n, rtol=1e-13, atol=0)
        for got, exp in ((b.x, x1), (b.y, y1), (b.u, u1), (b.v, v1)):
            assert np.allclose(got, exp, rtol=1e-11, atol=1e-14)


def _frames(overrides, threads):
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        sink = Frames()
        result = run(make_plan(sphlab.load_config(TANK, overrides)), sink)
    finally:
        numba.set_num_threads(old)
    return result, sink.frames


def test_number_density_one_and_two_threads_bit_identical():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba with at least 2 threads")
    ov = [*_two_fluids(False, 4.0, "top_bottom"), "particles.n_particles=900",
          "physics.density=number_density", "physics.kappa=1000", "time.t_end=0.1",
          "time.save_every=50"]
    r1, f1 = _frames(ov, 1)
    r2, f2 = _frames(ov, 2)
    assert (r1.status, r1.step) == (r2.status, r2.step)
    assert len(f1) == len(f2) > 2
    for (_, a), (_, b) in zip(f1, f2):
        for field in ("x", "y", "u", "v", "rho"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_formulation_recorded_in_the_run_record(tmp_path):
    from sphlab.cli import main

    out = tmp_path / "run.nc"
    assert main(["run", TANK, "-o", str(out), "--quiet", "--set", "particles.n_particles=100",
                 "--set", "time.t_end=0.01", "--set", "physics.density=number_density"]) == 0
    ds = sphlab.open_run(out)
    try:
        cfg = sphlab.config_from_dict(__import__("yaml").safe_load(ds.attrs["config"]))
        attrs = dict(ds.attrs)
    finally:
        ds.close()
    assert cfg.physics.density == "number_density"
    assert attrs["density_formulation"] == "number_density"
    assert "number-density form of Eq. 2" in attrs["title"]


def test_unknown_formulation_is_a_config_error():
    with pytest.raises(sphlab.ConfigError, match="physics.density"):
        sphlab.load_config(TANK, ["physics.density=volume"])


# ------------------------------------------------------------------ the tank at rest

def _crossings(p) -> int:
    """Particles on the wrong side of the interface: heavy (fluid 0) particles that are not
    among the n_heavy lowest (equal to the number of light particles below them)."""
    heavy = p.fluid == 0
    lowest = np.zeros(len(p), bool)
    lowest[np.argsort(p.y, kind="stable")[: heavy.sum()]] = True
    return int(np.sum(heavy & ~lowest))


def rest_tank(formulation: str, ratio: float, n: int = 800):
    """(status, time reached, max speed in the last frame, crossings there) of a two-layer
    tank at rest, heavy below (fluid 0) at rest-density ratio ``ratio``, gravity on,
    0.5 s; kappa = 1000 (the mixing sweep's: Mach <= 0.1)."""
    cfg = sphlab.load_config(TANK, [*_two_fluids(True, ratio), f"particles.n_particles={n}",
                                    "physics.kappa=1000", f"physics.density={formulation}",
                                    "time.t_end=0.5", "time.save_every=100000"])
    sink = Frames()
    result = run(make_plan(cfg), sink)
    t, p = sink.frames[-1]
    return result.status, t, float(np.hypot(p.u, p.v).max()), _crossings(p)


# Measured (800 particles, 0.5 s, 2 cores): number_density 1:4 ok, max speed 2.28 m/s, 12
# crossings; the 1:1 tank (no contrast, the method's own noise on this lattice) 1.97-2.17
# m/s, 6-7 crossings; seed 1:4 unstable (energy) at t = 0.23 s with 6.9 m/s. Bounds: the
# 1:1 noise with a margin.
QUIET_SPEED = 3.0  # m s-1
QUIET_CROSSINGS = 25


def test_two_layer_tank_at_rest_number_density_stays_quiet():
    status, t, vmax, crossings = rest_tank("number_density", 4.0)
    assert status == "ok" and t == pytest.approx(0.5, abs=1e-3)
    assert vmax < QUIET_SPEED
    assert crossings < QUIET_CROSSINGS


def test_two_layer_tank_at_rest_seed_shows_the_interface_artefact():
    status, t, vmax, crossings = rest_tank("seed", 4.0)
    assert status == "unstable" or vmax >= QUIET_SPEED, (status, t, vmax, crossings)


def test_neutral_tank_both_formulations_give_the_same_frames():
    """1:1 with equal masses (mass rule seed): the two formulations give the same frames
    to round-off (a relative 1e-9 over 200 steps; later the flow amplifies round-off)."""
    base = [*_two_fluids(True, 1.0), "particles.n_particles=800", "physics.kappa=1000",
            "particles.mass=seed", "time.save_every=20"]
    cfg = sphlab.load_config(TANK, [*base, "time.t_end=1e-3"])
    steps = 200
    ov = [*base, f"time.t_end={steps * make_plan(cfg).dt}"]
    _, a = _frames([*ov, "physics.density=seed"], 1)
    _, b = _frames([*ov, "physics.density=number_density"], 1)
    assert len(a) == len(b) == steps // 20 + 1
    for (_, pa), (_, pb) in zip(a, b):
        for field in ("x", "y", "u", "v", "rho"):
            ga, gb = getattr(pa, field), getattr(pb, field)
            scale = max(np.abs(ga).max(), 1e-300)
            assert np.abs(ga - gb).max() <= 1e-9 * scale, field


def test_the_default_is_seed():
    cfg = sphlab.load_config(None, ["particles.n_particles=100"])
    assert cfg.physics.density == "seed" and make_plan(cfg).density_name == "seed"

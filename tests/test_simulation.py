import numba
import numpy as np
import pytest
import reference

import sphlab
from sphlab.plan import make_plan
from sphlab.simulation import initial_state, run


class Frames:
    def __init__(self):
        self.frames, self.times = [], []

    def write_frame(self, step, t, particles, g=None, flux=None):
        self.frames.append(particles.copy())
        self.times.append(t)


def _run(overrides, threads=None):
    cfg = sphlab.load_config("config/scenarios/dam_break.yaml", overrides)
    sink = Frames()
    if threads is not None:
        old = numba.get_num_threads()
        numba.set_num_threads(threads)
    try:
        result = run(make_plan(cfg), sink)
    finally:
        if threads is not None:
            numba.set_num_threads(old)
    return cfg, result, sink


def test_dam_break_smoke():
    """No NaN, the fluid stays in the box, and the kinetic energy decays after the surge."""
    cfg, result, sink = _run(["particles.n_particles=900", "time.t_end=2.0",
                              "time.save_every=20"])
    assert result.status == "ok", result.reason
    ke = []
    for p in sink.frames:
        assert np.all(np.isfinite(p.x)) and np.all(np.isfinite(p.u))
        assert p.x.min() >= 0 and p.x.max() <= 1 and p.y.min() >= 0 and p.y.max() <= 1
        ke.append(0.5 * np.sum(p.mass * (p.u**2 + p.v**2)))
    ke = np.array(ke)
    peak = int(np.argmax(ke))
    assert 0 < peak < len(ke) - 1
    assert ke[-1] < 0.5 * ke[peak]
    # the surge: the front has crossed the box within the first 0.5 s
    t = np.array(sink.times)
    front = [np.quantile(p.x, 0.99) for p in sink.frames]
    assert front[0] < 0.5 and max(f for f, tt in zip(front, t) if tt <= 0.5) > 0.9


def test_mean_initial_density_is_rho0_with_normalize():
    cfg, result, sink = _run(["particles.n_particles=400", "time.t_end=0.001"])
    assert np.mean(sink.frames[0].rho) == pytest.approx(1000.0, rel=1e-12)


def test_seed_mass_rule():
    cfg = sphlab.load_config(None, ["particles.mass=seed", "particles.n_particles=400"])
    s = make_plan(cfg)
    area = 0.5 * (s.particles.y.max() + 0.5 * s.spacing)
    assert np.allclose(s.particles.mass, 1000.0 * area / len(s.particles), rtol=1e-12)


def test_results_identical_for_one_and_two_threads():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba with at least 2 threads")
    over = ["particles.n_particles=1600", "time.t_end=0.2", "time.save_every=25"]
    _, r1, s1 = _run(over, threads=1)
    _, r2, s2 = _run(over, threads=2)
    assert len(s1.frames) == len(s2.frames) > 2
    for a, b in zip(s1.frames, s2.frames):
        for name in ("x", "y", "u", "v", "rho"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_unstable_verdict_identical_for_one_and_two_threads():
    """An unstable run is data (the kappa x mu sweep maps them): its status, step, reason
    and saved frames do not depend on the number of threads."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs numba with at least 2 threads")
    for over in (["physics.kappa=1e6", "time.dt=1e-3"],  # blows up (nonfinite/outside/cfl)
                 ["particles.h_factor=1.8", "time.t_end=3.0"]):  # gains energy
        over = ["particles.n_particles=400", "time.t_end=0.5", "time.save_every=5", *over]
        _, r1, s1 = _run(over, threads=1)
        _, r2, s2 = _run(over, threads=2)
        assert r1.status == r2.status == "unstable"
        assert (r1.step, r1.reason) == (r2.step, r2.reason)
        assert len(s1.frames) == len(s2.frames)
        for name in ("x", "y", "u", "v", "rho"):
            assert np.array_equal(getattr(s1.frames[-1], name), getattr(s2.frames[-1], name))


def test_total_energy_against_numpy():
    """total_energy (the energy check) equals the formula evaluated with numpy, and is
    the same for one and two threads (fixed chunks)."""
    from sphlab.kernels import total_energy

    rng = np.random.default_rng(3)
    n = 1001
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    u, v = rng.normal(0, 1, n), rng.normal(0, 1, n)
    m = rng.uniform(0.1, 0.2, n)
    rho0 = np.where(rng.random(n) < 0.5, 1000.0, 2000.0)
    rho = rho0 * rng.uniform(0.9, 1.2, n)
    kappa, gx, gy, xref, yref = 300.0, 0.5, -9.81, 0.0, 0.0
    ratio = rho / rho0
    expected = np.sum(m * (0.5 * (u**2 + v**2) - gx * (x - xref) - gy * (y - yref)
                           + kappa * (np.log(ratio) + 1 / ratio - 1)))
    got = total_energy(x, y, u, v, m, rho, rho0, kappa, gx, gy, xref, yref)
    assert got == pytest.approx(expected, rel=1e-12)
    if numba.config.NUMBA_NUM_THREADS >= 2:
        old = numba.get_num_threads()
        try:
            numba.set_num_threads(1)
            one = total_energy(x, y, u, v, m, rho, rho0, kappa, gx, gy, xref, yref)
        finally:
            numba.set_num_threads(old)
        assert one == got


def test_unstable_run_is_reported_not_raised():
    cfg, result, sink = _run(["particles.n_particles=400", "physics.kappa=1e6",
                              "time.dt=1e-3", "time.t_end=0.5"])
    assert result.status == "unstable"
    assert result.reason.split(":")[0] in {"nonfinite", "outside", "cfl", "density", "energy"}
    assert result.step < 500 and len(sink.frames) >= 2  # the failing frame is saved too


def test_density_check_stops_at_the_first_configuration_over_the_limit():
    """stability.max_density_ratio: the run stops at step 0 when some rho/rho0 of the
    initial configuration exceeds the limit, and the reason gives that maximum."""
    cfg, r0, s0 = _run(["particles.n_particles=400", "time.t_end=0.01"])
    p = s0.frames[0]
    worst = float(np.max(p.rho / p.rho0))
    assert r0.status == "ok" and worst > 1.0
    limit = 1.0 + 0.5 * (worst - 1.0)
    cfg, result, sink = _run(["particles.n_particles=400", "time.t_end=0.01",
                              f"stability.max_density_ratio={limit!r}"])
    assert result.status == "unstable" and result.step == 0 and len(sink.frames) == 1
    assert result.reason == f"density: max rho/rho0 = {worst:.4g} > {limit:g}"


def test_frames_recomputed_from_the_file_with_an_independent_step(tmp_path):
    """save_every = 1: frame n+1 of the file follows from frame n by Eq. 2-8 (rtol 1e-8)."""
    cfg = sphlab.load_config("config/scenarios/dam_break.yaml", [
        "particles.n_particles=300", "time.t_end=0.05", "time.save_every=1", "time.dt=2.5e-3",
        "walls.beta=0.5",
    ])
    path = tmp_path / "run.nc"
    assert sphlab.simulate(cfg, path).status == "ok"
    with sphlab.open_run(path) as ds:
        a = ds.attrs
        box = a["domain"]
        g = a["g"]
        m, rho0 = ds.mass.values, ds.rho0.values
        xs, ys, us, vs, rhos = (ds[k].values for k in ("x", "y", "u", "v", "rho"))
        assert ds.sizes["time"] == a["n_steps"] + 1 == 21
        assert np.allclose(np.diff(ds.time.values), a["dt"])
    worst = 0.0
    for n in range(xs.shape[1] - 1):
        x1, y1, u1, v1, rho = reference.step(
            xs[:, n], ys[:, n], us[:, n], vs[:, n], m, rho0, a["h"], a["kappa"], a["mu"], g,
            a["beta"], a["dt"], box)
        assert np.allclose(rho, rhos[:, n], rtol=1e-12)
        for got, exp in ((xs[:, n + 1], x1), (ys[:, n + 1], y1), (us[:, n + 1], u1),
                         (vs[:, n + 1], v1)):
            scale = np.abs(exp).max()
            worst = max(worst, np.abs(got - exp).max() / scale)
    assert worst < 1e-12  # the contract is 1e-8; measured about 4e-15


def test_energy_is_checked_every_energy_every_steps():
    """h = 1.8 spacings gains energy (README): with energy_every = 1 the run stops at the
    first step past the limit; with 7 at the first multiple of 7 from there on."""
    over = ["particles.n_particles=400", "particles.h_factor=1.8", "time.t_end=3.0"]
    _, every1, _ = _run(over + ["stability.energy_every=1"])
    _, every7, sink = _run(over + ["stability.energy_every=7"])
    for r in (every1, every7):
        assert r.status == "unstable" and r.reason.startswith("energy"), r.reason
    assert every7.step % 7 == 0
    assert every1.step <= every7.step < every1.step + 7
    with pytest.raises(sphlab.ConfigError, match="stability.energy_every"):
        sphlab.load_config(None, ["stability.energy_every=0"])

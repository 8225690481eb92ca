import numpy as np
import pytest
import reference

from sphlab.boundaries.walls import reflect_walls
from sphlab.integrate import default_dt, semi_implicit_euler


def _reflect(x, y, u, v, beta, box=(0.0, 1.0, 0.0, 1.0), fixed=None):
    x, y, u, v = (np.array(a, dtype=float) for a in (x, y, u, v))
    fixed = np.zeros(x.size, bool) if fixed is None else np.asarray(fixed)
    reflect_walls(x, y, u, v, fixed, *box, beta)
    return x, y, u, v


@pytest.mark.parametrize(
    "pos, vel, beta, exp_pos, exp_vel",
    [
        ((-0.01, 0.5), (-1.0, 0.3), 0.75, (0.01, 0.5), (0.75, 0.3)),  # left wall
        ((1.02, 0.5), (2.0, -0.4), 0.75, (0.98, 0.5), (-1.5, -0.4)),  # right wall
        ((0.3, -0.05), (0.2, -3.0), 0.5, (0.3, 0.05), (0.2, 1.5)),  # floor
        ((0.3, 1.001), (0.2, 1.0), 0.0, (0.3, 0.999), (0.2, -0.0)),  # ceiling, beta = 0
        ((-0.1, -0.2), (-1.0, -2.0), 1.0, (0.1, 0.2), (1.0, 2.0)),  # corner, beta = 1
        ((0.4, 0.6), (-1.0, -2.0), 0.75, (0.4, 0.6), (-1.0, -2.0)),  # inside: untouched
        ((0.0, 1.0), (-1.0, 2.0), 0.75, (0.0, 1.0), (-1.0, 2.0)),  # on the wall: not crossed
    ],
)
def test_wall_reflection_eq7_8(pos, vel, beta, exp_pos, exp_vel):
    x, y, u, v = _reflect([pos[0]], [pos[1]], [vel[0]], [vel[1]], beta)
    assert (x[0], y[0]) == pytest.approx(exp_pos, abs=1e-15)
    assert (u[0], v[0]) == pytest.approx(exp_vel, abs=1e-15)


def test_wall_reflection_offset_box_and_fixed_particles():
    box = (-2.0, 3.0, 1.0, 4.0)
    x, y, u, v = _reflect([-2.5, -2.5], [4.5, 4.5], [-1, -1], [1, 1], 0.5, box, [False, True])
    assert (x[0], y[0], u[0], v[0]) == pytest.approx((-1.5, 3.5, 0.5, -0.5))
    assert (x[1], y[1], u[1], v[1]) == (-2.5, 4.5, -1.0, 1.0)  # fixed: never moved


def test_free_fall_semi_implicit_euler_exact():
    """One particle, force = rho g: v_n = n dt g and y_n = y0 + dt^2 g n (n + 1) / 2."""
    x, y, u, v = (np.array([a]) for a in (0.5, 0.9, 0.0, 0.0))
    rho = np.array([1000.0])
    g = -9.81
    dt, n = 1e-3, 50
    for _ in range(n):
        semi_implicit_euler(x, y, u, v, np.array([0.0]), rho * g, rho, np.array([False]), dt)
    assert v[0] == pytest.approx(n * dt * g, rel=1e-13)
    assert y[0] == pytest.approx(0.9 + dt**2 * g * n * (n + 1) / 2, rel=1e-13)
    assert u[0] == 0 and x[0] == 0.5


def test_default_dt_bounds():
    dt = default_dt(0.02, 100.0, 0.1, 1000.0, 9.81, 1.0, cfl=0.25)
    c, vref = 10.0, np.sqrt(2 * 9.81)
    assert dt == pytest.approx(0.25 * 0.02 / (c + vref))
    # a large viscosity takes over
    assert default_dt(0.02, 100.0, 1e4, 1000.0, 9.81, 1.0) == pytest.approx(
        0.25 * 1000 * 0.02**2 / (10 * 1e4))
    assert default_dt(0.02, 1e6, 0.0, 1000.0, 0.0, 1.0) == pytest.approx(0.25 * 0.02 / 1e3)


def test_one_full_step_against_independent_implementation():
    """bins -> Eq. 2 -> Eq. 3-4 -> Eq. 5-6 -> Eq. 7-8 of sphlab vs tests/reference.py."""
    import sphlab
    from sphlab.plan import make_plan
    from sphlab.simulation import initial_state, run

    cfg = sphlab.load_config(None, [
        "particles.n_particles=150", "time.dt=5e-3", "time.t_end=5e-3", "time.save_every=1",
        "physics.kappa=300", "physics.mu=0.5", "walls.beta=0.6",
        "stability.max_energy_growth=null",  # a violent made-up state: test arithmetic only
    ])
    s = make_plan(cfg)
    state = initial_state(s)
    p = state.particles
    rng = np.random.default_rng(5)
    p.u[:] = rng.uniform(-8.0, 8.0, len(p))  # strong velocities: some particles hit the walls
    p.v[:] = rng.uniform(-8.0, 8.0, len(p))
    start = p.copy()

    class Frames:
        def __init__(self):
            self.frames = []

        def write_frame(self, step, t, particles, g=None, flux=None):
            self.frames.append(particles.copy())

    sink = Frames()
    result = run(s, sink, state=state)
    assert result.status == "ok", result.reason
    assert len(sink.frames) == 2
    x1, y1, u1, v1, rho_n = reference.step(
        start.x, start.y, start.u, start.v, start.mass, start.rho0, s.h, 300.0, 0.5,
        (0.0, -9.81), 0.6, s.dt, (0.0, 1.0, 0.0, 1.0))
    f0, f1 = sink.frames
    assert np.allclose(f0.rho, rho_n, rtol=1e-13, atol=0)
    fx, fy = reference.forces(start.x, start.y, start.u, start.v, start.mass, rho_n,
                              start.rho0, s.h, 300.0, 0.5, (0.0, -9.81))
    x_free = start.x + s.dt * (start.u + s.dt * fx / rho_n)
    y_free = start.y + s.dt * (start.v + s.dt * fy / rho_n)
    crossed = (x_free < 0) | (y_free < 0) | (x_free > 1) | (y_free > 1)
    assert crossed.any(), "the test should exercise the walls"
    for got, exp in ((f1.x, x1), (f1.y, y1), (f1.u, u1), (f1.v, v1)):
        assert np.allclose(got, exp, rtol=1e-12, atol=1e-15)
    assert np.allclose(f1.rho, reference.density(x1, y1, start.mass, s.h), rtol=1e-13)


@pytest.mark.parametrize("open_left, open_right", [(False, False), (True, False), (False, True)])
def test_one_pass_advance_equals_euler_walls_and_checks(open_left, open_right):
    """The run loop's one-pass kernel (box without obstacles) gives bit for bit the arrays
    and violation counts of semi_implicit_euler, reflect_walls_sides and _count_violations
    in turn, with fixed particles, wall crossings, a NaN and a too-fast particle."""
    from sphlab.boundaries.walls import reflect_walls_sides
    from sphlab.kernels import advance_in_box as _advance_in_box
    from sphlab.kernels import count_violations as _count_violations

    rng = np.random.default_rng(5)
    n = 4000
    state = [rng.uniform(-0.05, 1.05, n), rng.uniform(-0.05, 1.05, n),
             rng.normal(0, 2, n), rng.normal(0, 2, n)]
    state[2][7] = np.nan  # non-finite
    state[3][8] = 1e4  # too fast (and out)
    fx, fy = rng.normal(0, 1e4, n), rng.normal(0, 1e4, n)
    rho = rng.uniform(900, 1100, n)
    fixed = rng.random(n) < 0.1
    dt, beta, vmax2 = 1e-3, 0.75, 25.0
    a = [s.copy() for s in state]
    semi_implicit_euler(*a, fx, fy, rho, fixed, dt)
    reflect_walls_sides(*a, fixed, 0.0, 1.0, 0.0, 1.0, beta, open_left, open_right)
    lo = -np.inf if open_left else 0.0
    hi = np.inf if open_right else 1.0
    counts = _count_violations(*a, lo, hi, 0.0, 1.0, vmax2)
    b = [s.copy() for s in state]
    fused = _advance_in_box(*b, fx, fy, rho, fixed, dt, 0.0, 1.0, 0.0, 1.0, beta, open_left,
                            open_right, vmax2)
    assert tuple(fused) == tuple(counts)
    assert counts[0] >= 1 and counts[1] >= 1 and counts[2] >= 1
    for s, t in zip(a, b):
        assert np.array_equal(s, t, equal_nan=True)
    # and both equal Eq. 5-8 and the checks written out in numpy
    x, y, u, v = (s.copy() for s in state)
    move = ~fixed
    u1, v1 = u + dt * fx / rho, v + dt * fy / rho
    x1, y1 = x + dt * u1, y + dt * v1
    for pos, vel, lo_, hi_ in ((x1, u1, lo, hi), (y1, v1, 0.0, 1.0)):
        low, high = pos < lo_, pos > hi_
        pos[:] = np.where(low, 2 * lo_ - pos, np.where(high, 2 * hi_ - pos, pos))
        vel[:] = np.where(low | high, -beta * vel, vel)
    ref = [np.where(move, new, old) for new, old in ((x1, x), (y1, y), (u1, u), (v1, v))]
    for s, t in zip(ref, b):
        assert np.array_equal(s, t, equal_nan=True)
    xr, yr, ur, vr = ref
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(xr) & np.isfinite(yr) & np.isfinite(ur) & np.isfinite(vr))
        out = ~bad & ((xr < lo) | (xr > hi) | (yr < 0.0) | (yr > 1.0))
        fast = ~bad & ~out & (ur * ur + vr * vr > vmax2)
    assert tuple(fused) == (bad.sum(), out.sum(), fast.sum())

import numpy as np
import pytest
import reference

import sphlab
from support import count_inside

from sphlab.boundaries.obstacles import obstacle_arrays, reflect_obstacles
from sphlab.plan import make_plan
from sphlab.simulation import run

BOX = (0.0, 1.0, 0.0, 1.0)


def _obstacles(spec):
    return sphlab.load_config(None, [f"obstacles={spec}"]).obstacles


def _reflect(spec, x, y, u, v, beta=0.75):
    discs, verts, offsets, exposed = obstacle_arrays(_obstacles(spec), BOX)
    arrs = [np.atleast_1d(np.array(a, float)) for a in (x, y, u, v)]
    reflect_obstacles(*arrs, np.zeros(arrs[0].size, bool), discs, verts, offsets, exposed,
                      beta, 1.0)
    return arrs


def test_disc_reflection_hand_computed():
    x, y, u, v = _reflect("[{type: disc, x: 0.7, y: 0.5, r: 0.1}]", 0.75, 0.5, -1.0, 0.3)
    assert (x[0], y[0]) == pytest.approx((0.85, 0.5))
    assert (u[0], v[0]) == pytest.approx((0.75, 0.3))  # normal part x -beta, tangential kept


def test_rectangle_and_polygon_reflection_hand_computed():
    rect = "[{type: rectangle, xmin: 0.4, xmax: 0.6, ymin: 0.2, ymax: 0.3}]"
    x, y, u, v = _reflect(rect, 0.5, 0.29, 0.2, -2.0, beta=0.5)  # just below the top edge
    assert (x[0], y[0]) == pytest.approx((0.5, 0.31))
    assert (u[0], v[0]) == pytest.approx((0.2, 1.0))
    # the same square given clockwise: same answer
    cw = "[{type: polygon, points: [[0.4, 0.2], [0.4, 0.3], [0.6, 0.3], [0.6, 0.2]]}]"
    assert _reflect(cw, 0.5, 0.29, 0.2, -2.0, beta=0.5)[1][0] == pytest.approx(0.31)


def test_slanted_edge_reflection_hand_computed():
    """Triangle with hypotenuse x + y = 0.8 (outward normal (1, 1)/sqrt 2): a particle
    0.02/sqrt 2 inside it is mirrored to x + y = 0.82; its normal velocity -1.5/sqrt 2
    becomes +beta 1.5/sqrt 2, the tangential part (-0.25, 0.25) is kept."""
    tri = "[{type: polygon, points: [[0.4, 0.2], [0.6, 0.2], [0.4, 0.4]]}]"
    x, y, u, v = _reflect(tri, 0.45, 0.33, -1.0, -0.5, beta=0.5)
    assert (x[0], y[0]) == pytest.approx((0.47, 0.35), abs=1e-12)
    assert (u[0], v[0]) == pytest.approx((-0.25 + 0.375, 0.25 + 0.375), abs=1e-12)


def test_inside_test_against_matplotlib_path():
    """inside_mask (discs and polygons, a concave one included) against matplotlib's
    independent point-in-path test and the disc formula, on random points."""
    from matplotlib.path import Path as MplPath

    from sphlab.boundaries.obstacles import inside_mask

    poly = [[0.4, 0.6], [0.7, 0.6], [0.7, 0.9], [0.6, 0.7], [0.4, 0.9]]
    spec = f"[{{type: disc, x: 0.3, y: 0.3, r: 0.1}}, {{type: polygon, points: {poly}}}]"
    discs, verts, offsets, _ = obstacle_arrays(_obstacles(spec), BOX)
    rng = np.random.default_rng(11)
    x, y = rng.uniform(0, 1, (2, 50000))
    got = np.zeros(x.size, dtype=np.bool_)
    inside_mask(x, y, discs, verts, offsets, got)
    expected = (np.hypot(x - 0.3, y - 0.3) < 0.1) | MplPath(poly).contains_points(
        np.c_[x, y])
    assert expected.sum() > 2000
    assert np.array_equal(got, expected)


def test_edges_on_a_wall_are_not_surfaces():
    tri = "[{type: polygon, points: [[0.85, 0.0], [1.0, 0.0], [1.0, 0.3]]}]"
    x, y, u, v = _reflect(tri, 0.95, 0.01, 0.5, -0.1)  # nearest edge is the floor: skipped
    assert y[0] >= 0.0 and x[0] < 1.0
    discs, verts, offsets, exposed = obstacle_arrays(_obstacles(tri), BOX)
    assert exposed.sum() == 1  # only the slope faces the fluid


def test_no_particle_is_left_inside_after_reflection():
    spec = ("[{type: disc, x: 0.3, y: 0.3, r: 0.1}, {type: rectangle, xmin: 0.6, xmax: 0.8,"
            " ymin: 0.0, ymax: 0.2}, {type: polygon, points: [[0.4, 0.6], [0.7, 0.6],"
            " [0.7, 0.9], [0.6, 0.7], [0.4, 0.9]]}]")  # a concave polygon
    rng = np.random.default_rng(4)
    x, y = rng.uniform(0, 1, (2, 20000))
    u, v = rng.normal(0, 1, (2, 20000))
    discs, verts, offsets, exposed = obstacle_arrays(_obstacles(spec), BOX)
    assert count_inside(x, y, discs, verts, offsets) > 1000
    x, y, u, v = _reflect(spec, x, y, u, v)
    assert count_inside(x, y, discs, verts, offsets) == 0


def test_dam_break_with_obstacles_never_enters_them():
    spec = ("[{type: disc, x: 0.7, y: 0.15, r: 0.08}, {type: polygon, points: [[0.85, 0.0],"
            " [1.0, 0.0], [1.0, 0.3]]}, {type: rectangle, xmin: 0.2, xmax: 0.3, ymin: 0.3,"
            " ymax: 0.4}]")
    cfg = sphlab.load_config(None, [f"obstacles={spec}", "particles.n_particles=900",
                                    "time.t_end=1.0", "time.save_every=10"])
    discs, verts, offsets, _ = obstacle_arrays(cfg.obstacles)

    class Sink:
        n = 0

        def write_frame(self, step, t, p, g=None, flux=None):
            assert count_inside(p.x, p.y, discs, verts, offsets) == 0
            Sink.n += 1

    result = run(make_plan(cfg), Sink())
    assert result.status == "ok", result.reason
    assert Sink.n > 10


@pytest.mark.parametrize("spec, key", [
    ("[{type: disc, x: 0.95, y: 0.5, r: 0.1}]", "obstacles.0"),  # sticks out of the box
    ("[{type: disc, x: 0.5, y: 0.5, r: -0.1}]", "obstacles.0.r"),
    ("[{type: disc, x: 0.5, y: 0.5}]", "obstacles.0.r"),
    ("[{type: polygon, points: [[0, 0], [1, 1]]}]", "obstacles.0.points"),
    ("[{type: rectangle, xmin: 0.5, xmax: 0.4, ymin: 0, ymax: 0.1}]", "obstacles.0.xmax"),
    ("[{type: disc, x: 0.5, y: 0.5, r: 0.1, xmin: 0.2}]", "obstacles.0.xmin"),
])
def test_bad_obstacle_config(spec, key):
    with pytest.raises(sphlab.ConfigError) as err:
        sphlab.load_config(None, [f"obstacles={spec}"])
    assert err.value.path == key


@pytest.mark.parametrize("points, defect", [
    ([[0.6, 0.1], [0.8, 0.1], [0.7, 0.3]], ""),
    ([[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.3, 0.2], [0.1, 0.5]], ""),  # concave
    ([[0.1, 0.1], [0.3, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]], ""),  # straight angle
    ([[0.6, 0.1], [0.8, 0.1], [0.8, 0.1], [0.7, 0.3]], "vertices 1 and 2 coincide"),
    ([[0.6, 0.1], [0.8, 0.1], [0.7, 0.3], [0.6, 0.1]], "vertices 3 and 0 coincide"),
    ([[0.1, 0.1], [0.5, 0.4], [0.5, 0.1], [0.1, 0.3]], "edges 0 and 2 cross or touch"),
    ([[0.5, 0.9], [0.3, 0.2], [0.8, 0.6], [0.2, 0.6], [0.7, 0.2]],  # pentagram
     "edges 0 and 2 cross or touch"),
    ([[0.1, 0.1], [0.5, 0.1], [0.3, 0.1], [0.3, 0.5]], "edges 0 and 1 overlap"),  # folds back
    ([[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.3, 0.1], [0.1, 0.5]],  # vertex on an edge
     "edges 0 and 2 cross or touch"),
])
def test_polygon_simplicity_hand_cases(points, defect):
    """Hand-made polygons: simple ones pass; a repeated vertex, crossing edges, an edge
    folding back, a vertex touching another edge are refused (the reflection would divide
    by a zero edge length or pick a wrong inside)."""
    from sphlab.geometry import polygon_defect as _polygon_defect

    assert _polygon_defect([tuple(p) for p in points]) == defect
    spec = f"[{{type: polygon, points: {points}}}]"
    if defect:
        with pytest.raises(sphlab.ConfigError, match="a simple polygon") as err:
            sphlab.load_config(None, [f"obstacles={spec}"])
        assert err.value.path == "obstacles.0.points"
    else:
        sphlab.load_config(None, [f"obstacles={spec}"])


def test_external_acceleration_shake_and_switch():
    cfg = sphlab.load_config(None, ["forcing.shake_amplitude=[2.0, 0.0]",
                                    "forcing.shake_frequency=0.5", "forcing.switch_time=1.0",
                                    "forcing.gravity_after=[-3.0, -5.0]"])
    g = make_plan(cfg).forcing.at
    assert g(0.0) == pytest.approx((0.0, -9.81))
    assert g(0.5) == pytest.approx((2.0, -9.81))  # sin(pi/2)
    assert g(1.5) == pytest.approx((-3.0 - 2.0, -5.0))  # sin(3pi/2)
    assert cfg.forcing.time_dependent
    assert not sphlab.load_config(None, []).forcing.time_dependent


def test_shaken_tank_record_holds_g_of_t_and_frames_follow_from_it(tmp_path):
    """The run record stores g(t^n); frame n+1 follows from frame n with that g."""
    cfg = sphlab.load_config(None, [
        "particles.n_particles=200", "time.dt=2e-3", "time.t_end=0.04", "time.save_every=1",
        "forcing.shake_amplitude=[4.0, 0.0]", "forcing.shake_frequency=5.0"])
    path = tmp_path / "shake.nc"
    assert sphlab.simulate(cfg, path).status == "ok"
    with sphlab.open_run(path) as ds:
        t = ds.time.values
        assert np.allclose(ds.g_x.values, 4.0 * np.sin(2 * np.pi * 5.0 * t))
        a = ds.attrs
        xs, ys, us, vs = (ds[k].values for k in ("x", "y", "u", "v"))
        m, rho0 = ds.mass.values, ds.rho0.values
        gx, gy = ds.g_x.values, ds.g_y.values
    for n in range(xs.shape[1] - 1):
        x1, y1, u1, v1, _ = reference.step(xs[:, n], ys[:, n], us[:, n], vs[:, n], m, rho0,
                                           a["h"], a["kappa"], a["mu"], (gx[n], gy[n]),
                                           a["beta"], a["dt"], a["domain"])
        assert np.allclose(us[:, n + 1], u1, rtol=1e-10, atol=1e-13)
        assert np.allclose(xs[:, n + 1], x1, rtol=1e-10, atol=1e-13)


def test_forcing_disables_the_energy_check():
    """A strongly shaken tank gains energy from the forcing: that is not an instability."""
    cfg = sphlab.load_config(None, ["particles.n_particles=400", "time.t_end=1.0",
                                    "forcing.shake_amplitude=[8.0, 0.0]",
                                    "forcing.shake_frequency=1.5"])
    result = run(make_plan(cfg), None)
    assert result.status == "ok", result.reason

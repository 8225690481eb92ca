import numpy as np
import pytest

import sphlab
from sphlab.load import apply_override
from sphlab.spec import ConfigError
from support import particles_from_structured

from sphlab.particles import VARIABLES, Particles


def test_structured_array_round_trip():
    p = Particles.create([0.1, 0.2, 0.3], [0.4, 0.5, 0.6], u=[1, 2, 3], mass=2.0,
                         rho0=[1000, 2000, 1000], fluid=[0, 1, 0], fixed=[False, True, False])
    arr = p.as_structured()
    assert arr.dtype.names == tuple(VARIABLES)
    assert arr["u"].tolist() == [1, 2, 3] and arr["fixed"].tolist() == [False, True, False]
    q = particles_from_structured(arr)
    for name in VARIABLES:
        assert np.array_equal(getattr(q, name), getattr(p, name))


def test_in_id_order_restores_the_record_order():
    p = Particles.create(np.arange(5.0), np.zeros(5))
    perm = np.array([3, 0, 4, 1, 2])
    shuffled = Particles(**{n: getattr(p, n)[perm] for n in VARIABLES})
    back = shuffled.in_id_order()
    assert np.array_equal(back.x, p.x) and np.array_equal(back.id, np.arange(5))


def test_overrides_nested_lists_and_yaml11_numbers():
    data = {}
    apply_override(data, "fluids=[{name: a, rho0: 1000}, {name: b, rho0: 1000}]")
    apply_override(data, "fluids.1.rho0=4000")
    apply_override(data, "time.dt=1e-4")  # YAML 1.1 reads this as a string
    apply_override(data, "dam_break.layout=side_by_side")
    cfg = sphlab.config_from_dict(data)
    assert [f.rho0 for f in cfg.fluids] == [1000.0, 4000.0]
    assert cfg.time.dt == 1e-4
    with pytest.raises(ConfigError, match="fluids.5"):
        apply_override(data, "fluids.5.rho0=1")
    with pytest.raises(ConfigError, match="--set"):
        apply_override(data, "novalue")


def test_minus_zero_is_zero():
    """-0 and 0 are one value: one resolved config (and so one run in a study), and a
    record that says 0."""
    import math

    data = {}
    for item in ("walls.beta=-0", "physics.mu=-0.0", "physics.gravity=[-0.0, -9.81]"):
        apply_override(data, item)
    cfg = sphlab.config_from_dict(data)
    assert math.copysign(1.0, cfg.walls.beta) == 1.0
    assert math.copysign(1.0, cfg.physics.mu) == 1.0
    assert math.copysign(1.0, cfg.physics.gravity[0]) == 1.0
    plain = sphlab.config_from_dict({"walls": {"beta": 0}, "physics": {"mu": 0.0}})
    assert cfg.to_dict()["walls"] == plain.to_dict()["walls"]


def test_an_index_into_a_list_the_file_leaves_out_sets_one_entry_of_its_default():
    data = {"scenario": "dam_break"}
    apply_override(data, "forcing.shake_amplitude.0=3")
    apply_override(data, "physics.gravity.0=1.5")
    cfg = sphlab.config_from_dict(data)
    assert list(cfg.forcing.shake_amplitude) == [3.0, 0.0]
    assert list(cfg.physics.gravity) == [1.5, -9.81]
    with pytest.raises(ConfigError, match=r"forcing.gravity_after.2: got '2'; expected an "
                       r"index \(0 to 1\)"):
        apply_override(data, "forcing.gravity_after.2=1")
    apply_override(data, "dam_break.nothing.0=1")  # not a list: a section, refused by name
    with pytest.raises(ConfigError, match="dam_break.nothing"):
        sphlab.config_from_dict(data)


def test_two_fluid_layout_needs_two_fluids():
    with pytest.raises(ConfigError) as err:
        sphlab.load_config(None, ["dam_break.layout=top_bottom"])
    assert err.value.path == "dam_break.layout"


def test_config_round_trips_through_to_dict():
    cfg = sphlab.load_config("config/scenarios/dam_break.yaml", ["physics.kappa=321"])
    again = sphlab.config_from_dict(cfg.to_dict())
    assert again == cfg


def test_reorder_permutes_every_state_field():
    """The one-pass permutation of the run loop moves every STATE_FIELDS array alike."""
    from sphlab.particles import STATE_FIELDS, Particles
    from sphlab.simulation import _reorder

    rng = np.random.default_rng(0)
    n = 50
    p = Particles.create(rng.random(n), rng.random(n), u=rng.random(n), v=rng.random(n),
                         mass=rng.random(n), rho0=rng.random(n),
                         fluid=rng.integers(0, 3, n), fixed=rng.random(n) < 0.5)
    p.active[:] = rng.integers(0, 2, n)
    before = {name: getattr(p, name).copy() for name in STATE_FIELDS}
    order = rng.permutation(n)
    scratch = {}
    _reorder(p, order, scratch)
    for name in STATE_FIELDS:
        assert np.array_equal(getattr(p, name), before[name][order]), name
        assert getattr(p, name).dtype == before[name].dtype, name
    _reorder(p, np.argsort(order), scratch)  # the buffers are reused and swapped back
    for name in STATE_FIELDS:
        assert np.array_equal(getattr(p, name), before[name]), name


def test_reorder_of_uniform_fields_moves_only_what_differs():
    """A run whose fields other than x, y, u, v, id hold one value for every particle
    (one fluid, one mass, nothing fixed, every slot active) reorders only those five, and
    the result is the full reorder's; any particle that differs (a -0.0 mass among 0.0,
    one fixed particle, one inactive slot) makes the fields non-uniform."""
    from sphlab.particles import STATE_FIELDS, Particles
    from sphlab.simulation import _reorder, _uniform_fields

    rng = np.random.default_rng(1)
    n = 40

    def state():
        return Particles.create(rng.random(n), rng.random(n), u=rng.random(n),
                                v=rng.random(n), mass=np.full(n, 0.25),
                                rho0=np.full(n, 1000.0), fluid=np.full(n, 1),
                                fixed=np.zeros(n, bool))

    p = state()
    assert _uniform_fields(p)
    q = Particles(**{name: getattr(p, name).copy() for name in p.__dataclass_fields__})
    order = rng.permutation(n)
    kept = {name: getattr(p, name) for name in STATE_FIELDS}
    _reorder(p, order, {}, uniform=True)
    _reorder(q, order, {})
    for name in STATE_FIELDS:
        assert np.array_equal(getattr(p, name), getattr(q, name)), name
        assert (getattr(p, name) is kept[name]) == (name not in ("x", "y", "u", "v", "id"))
    for spoil in ("mass", "fixed", "active"):
        r = state()
        getattr(r, spoil)[7] = {"mass": -0.0, "fixed": True, "active": 0}[spoil]
        if spoil == "mass":
            r.mass[:] = 0.0
            r.mass[7] = -0.0
        assert not _uniform_fields(r), spoil

"""Every registered scenario runs a few steps from its config file; balloon specifics."""

from pathlib import Path

import numpy as np
import pytest

import sphlab
from sphlab.scenarios import get_scenario
from sphlab.plan import make_plan
from sphlab.simulation import initial_state, run

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sphlab.scenario_names())
def test_each_scenario_runs_a_few_steps(name):
    cfg_file = ROOT / "config" / "scenarios" / f"{name}.yaml"
    assert cfg_file.exists(), f"every scenario has config/scenarios/{name}.yaml"
    scenario = get_scenario(name)
    assert scenario.summary != name, "every scenario module has a docstring"
    assert scenario.name == name
    extra = ["jet.rate=200"] if name == "jet" else []  # the coarse pool limits the rate
    cfg = sphlab.load_config(str(cfg_file), ["particles.n_particles=300", "time.t_end=0.01",
                                             *extra])
    result = run(make_plan(cfg), None)
    assert result.status == "ok", result.reason
    assert result.step >= 1


def test_heavy_balloon_into_a_light_pool_keeps_fluid_ids_and_velocity():
    cfg = sphlab.load_config(str(ROOT / "config/scenarios/balloon.yaml"), [
        "fluids=[{name: light, rho0: 1000}, {name: heavy, rho0: 3000}]",
        "balloon.balloon_fluid=1", "balloon.v=-2.0", "particles.n_particles=600"])
    p = make_plan(cfg).particles
    heavy = p.fluid == 1
    assert heavy.sum() > 20 and (~heavy).sum() > 100
    assert np.all(p.v[heavy] == -2.0) and np.all(p.v[~heavy] == 0.0)
    assert np.all(p.rho0[heavy] == 3000.0)
    assert np.all(np.hypot(p.x[heavy] - 0.5, p.y[heavy] - 0.7) < 0.12)
    assert p.mass[heavy].mean() > 2 * p.mass[~heavy].mean()  # per-fluid mass normalisation


@pytest.mark.parametrize("override, key", [
    ("balloon.r=0.6", "balloon.x"),
    ("balloon.y=0.35", "balloon.y"),
    ("balloon.balloon_fluid=1", "balloon.balloon_fluid"),
    ("balloon.r=-0.1", "balloon.r"),
])
def test_bad_balloon_config(override, key):
    with pytest.raises(sphlab.ConfigError) as err:
        sphlab.load_config(str(ROOT / "config/scenarios/balloon.yaml"), [override])
    assert err.value.path == key


@pytest.mark.parametrize("name", sphlab.scenario_names())
@pytest.mark.parametrize("sets", [["particles.n_particles=300"], ["particles.n_particles=4321"],
                                  ["particles.spacing=0.013"]])
def test_the_spacing_hook_is_the_states_spacing(name, sets):
    """Every scenario declares its spacing without building its state, and the state it
    builds has exactly that spacing (the plan checks h, bins and steps from the hook
    before it allocates)."""
    cfg_file = ROOT / "config" / "scenarios" / f"{name}.yaml"
    extra = ["jet.rate=200"] if name == "jet" else []
    cfg = sphlab.load_config(str(cfg_file), [*sets, *extra])
    scenario = get_scenario(cfg.scenario)
    s = scenario.spacing(cfg)
    assert s is not None, f"{name} declares its spacing"
    assert s == scenario.make_initial_state(cfg).spacing


@pytest.mark.parametrize("name", sphlab.scenario_names())
@pytest.mark.parametrize("sets", [["particles.n_particles=300"], ["particles.n_particles=4321"],
                                  ["particles.spacing=0.013"], ["particles.spacing=0.0101"],
                                  ["particles.n_particles=20000"]])
def test_the_particle_count_hook_is_the_states_count(name, sets):
    """A scenario that declares its particle count without building its state builds
    exactly that many (the plan checks memory and record size from the hook)."""
    cfg_file = ROOT / "config" / "scenarios" / f"{name}.yaml"
    extra = ["jet.rate=200"] if name == "jet" else []
    cfg = sphlab.load_config(str(cfg_file), [*sets, *extra])
    scenario = get_scenario(cfg.scenario)
    n = scenario.particle_count(cfg)
    if name in ("dam_break", "jet", "balloon", "circle"):
        assert n is not None, f"{name} declares its particle count"
    if n is not None:
        assert n == len(scenario.make_initial_state(cfg).particles)


@pytest.mark.parametrize("name, sets", [
    ("dam_break", ["particles.n_particles=20000000", "time.t_end=1", "time.save_every=1"]),
    ("jet", ["particles.spacing=0.0004", "particles.max_particles=20000000",
             "time.save_every=1"])])
def test_a_record_too_large_is_refused_before_its_particles_exist(monkeypatch, name, sets):
    """2e7 particles whose record would pass 50 GB: refused by the DAG-time check from the
    particle count alone (building that lattice took 2.6 s and 1.8 GB), with the message
    the check after the state gives."""
    from sphlab.limits import Limits
    from sphlab.plan import run_size
    from sphlab.spec import ConfigError

    cfg = sphlab.load_config(str(ROOT / f"config/scenarios/{name}.yaml"), sets)
    scenario = get_scenario(name)
    small = sphlab.load_config(str(ROOT / f"config/scenarios/{name}.yaml"),
                               ["particles.n_particles=3000", "particles.max_particles=6000",
                                "time.save_every=1"])
    limits = Limits(max_memory=float("inf"), check_disk=False)
    tiny = Limits(max_memory=float("inf"), max_output=1e6, check_disk=False)
    with pytest.raises(ConfigError) as late:  # the check after the state, as before
        with monkeypatch.context() as m:
            m.setattr(type(scenario), "particle_count", lambda self, cfg: None)
            run_size(small, tiny)

    def no_state(self, cfg):
        raise AssertionError("the initial state was built")

    monkeypatch.setattr(type(scenario), "make_initial_state", no_state)
    with pytest.raises(ConfigError) as early:
        run_size(small, tiny)
    assert str(early.value) == str(late.value) and early.value.path == "time.save_every"
    with pytest.raises(ConfigError) as info:
        run_size(cfg, limits)
    assert info.value.path == "time.save_every" and "a record of at most 50 GB" in str(info.value)


def test_a_huge_run_is_refused_before_its_particles_exist(monkeypatch):
    """2e9 particles need 3e9 bins of h: refused from the spacing alone, naming the key."""
    from sphlab.limits import Limits
    from sphlab.plan import run_size
    from sphlab.spec import ConfigError

    scenario = get_scenario("dam_break")

    def no_state(cfg):
        raise AssertionError("the initial state was built")

    monkeypatch.setattr(type(scenario), "make_initial_state", lambda self, cfg: no_state(cfg))
    cfg = sphlab.load_config(str(ROOT / "config/scenarios/dam_break.yaml"),
                             ["particles.n_particles=2000000000"])
    with pytest.raises(ConfigError) as info:
        run_size(cfg, Limits(max_memory=float("inf"), check_disk=False))
    assert info.value.path == "domain" and "bins" in info.value.expected
    cfg = sphlab.load_config(str(ROOT / "config/scenarios/dam_break.yaml"),
                             ["particles.n_particles=1000", "time.dt=1e-9", "time.t_end=1"])
    with pytest.raises(ConfigError, match="steps") as info:
        run_size(cfg, Limits(max_memory=float("inf"), check_disk=False))
    assert info.value.path == "time.dt"


def test_the_early_checks_keep_the_order_of_the_errors():
    """A jet whose rate or source cannot be met is refused for that, as before the record
    size was checked ahead of the state, even when its record is also too large."""
    from sphlab.limits import Limits
    from sphlab.plan import run_size
    from sphlab.spec import ConfigError

    tiny = Limits(max_memory=float("inf"), max_output=1e4, check_disk=False)
    jet = str(ROOT / "config/scenarios/jet.yaml")
    with pytest.raises(ConfigError) as info:
        run_size(sphlab.load_config(jet, ["jet.rate=100000"]), tiny)
    assert info.value.path == "jet.rate"
    with pytest.raises(ConfigError) as info:
        run_size(sphlab.load_config(jet, ["jet.rate=1e9", "jet.speed=1e9"]), tiny)
    assert info.value.path == "jet.speed" and "particle slots" in info.value.expected
    with pytest.raises(ConfigError) as info:  # only the record: refused for it
        run_size(sphlab.load_config(jet, []), tiny)
    assert info.value.path == "time.save_every"


@pytest.mark.parametrize("name, sets", [
    ("balloon", ["balloon.pool_depth=0"]), ("balloon", ["balloon.r=0.0731", "balloon.y=0.7"]),
    ("circle", ["circle.tilt=17"]), ("circle", ["circle.fill_level=0.31", "circle.tilt=-40"]),
    ("circle", ["circle.fill_level=-0.45", "particles.spacing=0.0137"]),
    # points within one ulp of the balloon's circle (found by the review): a count
    # whose squares differ from the state's in the last bit is off by one here
    ("balloon", ["balloon.r=0.05831293676123755", "particles.spacing=0.0101"]),
    ("balloon", ["balloon.r=0.09594652115736242", "particles.spacing=0.008064516129032258"]),
    ("balloon", ["balloon.pool_depth=0", "balloon.r=0.21444102924617173",
                 "particles.spacing=0.013993869263360548"]),
    ("balloon", ["balloon.pool_depth=0", "balloon.y=0.6", "balloon.r=0.34863143899375354",
                 "particles.spacing=0.025907146035356116"])])
def test_the_particle_count_of_discs_and_tilted_fills(name, sets):
    cfg = sphlab.load_config(str(ROOT / "config" / "scenarios" / f"{name}.yaml"), sets)
    scenario = get_scenario(name)
    assert scenario.particle_count(cfg) == len(scenario.make_initial_state(cfg).particles)

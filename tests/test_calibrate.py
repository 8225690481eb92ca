"""Choices of code path by measurement: the override, the cache per CPU key, failure
modes, and the search's use of it. Only the logic is tested, never the speed (the
machine is shared)."""

import json

import pytest

from sphlab import calibrate

ENV = "SPHLAB_TEST_CHOICE"
CHOICES = ("fast", "slow")


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """The cache file in tmp_path, an empty in-process memo, no override set."""
    path = tmp_path / "cache" / calibrate.FILE_NAME
    monkeypatch.setattr(calibrate, "cache_path", lambda: path)
    monkeypatch.setattr(calibrate, "_memo", {})
    monkeypatch.delenv(ENV, raising=False)
    return path


class Measure:
    def __init__(self, choice="fast"):
        self.choice, self.calls = choice, 0

    def __call__(self):
        self.calls += 1
        return {"choice": self.choice, "fast_s": 1.0, "slow_s": 2.0}


def _choose(measure):
    return calibrate.choose("thing", CHOICES, measure, ENV)


def test_measured_once_then_read_from_the_cache(cache, monkeypatch):
    m = Measure("slow")
    assert _choose(m) == "slow" and m.calls == 1
    assert _choose(m) == "slow" and m.calls == 1  # remembered in the process
    entry = json.loads(cache.read_text())[calibrate.cpu_key()]["thing"]
    assert entry == {"choice": "slow", "fast_s": 1.0, "slow_s": 2.0,
                     "choices": ["fast", "slow"]}
    monkeypatch.setattr(calibrate, "_memo", {})  # a new process reads the file
    m2 = Measure("fast")
    assert _choose(m2) == "slow" and m2.calls == 0


def test_other_cpus_and_other_choices_are_kept(cache, monkeypatch):
    assert _choose(Measure("fast")) == "fast"
    assert calibrate.choose("other", ("a", "b"), lambda: {"choice": "b"}, ENV) == "b"
    monkeypatch.setattr(calibrate, "cpu_key", lambda: "another CPU | numba 9")
    m = Measure("slow")
    assert _choose(m) == "slow" and m.calls == 1
    data = json.loads(cache.read_text())
    assert len(data) == 2 and set(data["another CPU | numba 9"]) == {"thing"}
    (mine,) = [k for k in data if k != "another CPU | numba 9"]
    assert set(data[mine]) == {"thing", "other"}


@pytest.mark.parametrize("content", ["{not json", "[1, 2]", '{"KEY": 3}', '{"KEY": {"thing": 3}}',
                                     '{"KEY": {"thing": {"choice": "x"}}}',
                                     # chosen among other choices (an older sphlab's)
                                     '{"KEY": {"thing": {"choice": "fast"}}}',
                                     '{"KEY": {"thing": {"choice": "fast", "choices": '
                                     '["fast", "medium"]}}}'])
def test_a_broken_or_foreign_cache_is_measured_again(cache, content):
    cache.parent.mkdir(parents=True)
    cache.write_text(content.replace("KEY", calibrate.cpu_key()))
    m = Measure("slow")
    assert _choose(m) == "slow" and m.calls == 1
    assert json.loads(cache.read_text())[calibrate.cpu_key()]["thing"]["choice"] == "slow"


def test_an_unwritable_cache_is_not_an_error(cache, monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setattr(calibrate, "cache_path", lambda: blocker / calibrate.FILE_NAME)
    m = Measure()
    assert _choose(m) == "fast" and m.calls == 1


@pytest.mark.parametrize("value, expected", [("slow", "slow"), ("FAST", "fast"),
                                             (" slow ", "slow")])
def test_the_override_wins_and_measures_nothing(cache, monkeypatch, value, expected):
    monkeypatch.setenv(ENV, value)
    m = Measure()
    assert _choose(m) == expected
    assert m.calls == 0 and not cache.exists()


@pytest.mark.parametrize("value", ["auto", "", "Auto"])
def test_auto_measures(cache, monkeypatch, value):
    monkeypatch.setenv(ENV, value)
    m = Measure()
    assert _choose(m) == "fast" and m.calls == 1


def test_a_bad_override_is_named(cache, monkeypatch):
    monkeypatch.setenv(ENV, "fastest")
    with pytest.raises(ValueError, match="SPHLAB_TEST_CHOICE: got 'fastest'; expected fast, slow"):
        _choose(Measure())


def test_a_measurement_outside_the_choices_is_refused(cache):
    with pytest.raises(ValueError, match="chose 'medium'; expected one of fast, slow"):
        _choose(Measure("medium"))
    assert not cache.exists()


def test_the_cache_sits_in_numbas_cache_dir_when_set(monkeypatch, tmp_path):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert calibrate.cache_path() == tmp_path / calibrate.FILE_NAME
    monkeypatch.setattr(config, "CACHE_DIR", "")
    assert calibrate.cache_path().parent.name in ("__pycache__", "sphlab")


def test_the_key_names_the_cpu_and_versions(monkeypatch):
    import llvmlite
    import numba
    from numba.core import config

    key = calibrate.cpu_key()
    assert calibrate.cpu_model() in key
    assert f"numba {numba.__version__}" in key and f"llvmlite {llvmlite.__version__}" in key
    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,-avx512f")  # what numba compiles for
    assert calibrate.cpu_key() != key



def test_machine_names_tell_apart_cpus_that_share_a_model_name(monkeypatch):
    from numba.core import config

    monkeypatch.setattr(calibrate, "cpu_model", lambda: "AMD EPYC")
    monkeypatch.setattr(config, "CPU_NAME", "znver3")
    assert calibrate.machine_name() == "AMD EPYC, LLVM znver3"
    assert calibrate.machine_slug() == "amd_epyc_znver3"
    monkeypatch.setattr(config, "CPU_NAME", "znver5")
    assert calibrate.machine_slug() == "amd_epyc_znver5"
    monkeypatch.setattr(calibrate, "cpu_model", lambda: "Intel(R) Xeon(R) Processor @ 2.00GHz")
    monkeypatch.setattr(config, "CPU_NAME", "skylake-avx512")
    assert calibrate.machine_slug() == "intel_r_xeon_r_processor_2_00ghz_skylake_avx512"
    monkeypatch.setattr(config, "CPU_NAME", None)  # the host's own name
    import llvmlite.binding as llvm

    assert calibrate.llvm_cpu_name() == llvm.get_host_cpu_name()


# the search's use of it


def test_the_search_follows_the_override(cache, monkeypatch):
    import sphlab.neighbors as nb
    from sphlab.grid import make_grid

    monkeypatch.setattr(nb, "calibrate_search", lambda: pytest.fail("measured"))
    grid = make_grid(0, 1, 0, 1, 0.1)
    for value in nb.SEARCH_PATHS:
        monkeypatch.setenv(nb.SEARCH_ENV, value)
        assert nb.search_path() == value
        assert nb.NeighborSearch(grid, 0.1, 10).path == value
    assert nb.NeighborSearch(grid, 0.1, 10, path="plain").path == "plain"
    with pytest.raises(ValueError, match="path: got 'fast'; expected one of block, lut, plain"):
        nb.NeighborSearch(grid, 0.1, 10, path="fast")


def test_the_search_follows_the_measurement(cache, monkeypatch):
    import sphlab.neighbors as nb

    monkeypatch.delenv(nb.SEARCH_ENV, raising=False)
    monkeypatch.setattr(nb, "calibrate_search", lambda paths: {"choice": "lut"})
    assert nb.search_path() == "lut"
    assert json.loads(cache.read_text())[calibrate.cpu_key()]["search"] == {
        "choice": "lut", "choices": list(nb.SEARCH_PATHS)}


def test_without_the_compress_lut_and_plain_measured_and_block_refused(cache, monkeypatch):
    import sphlab.neighbors as nb

    monkeypatch.setattr(nb, "_blocks_compile", lambda: False)
    measured = []
    monkeypatch.setattr(nb, "calibrate_search",
                        lambda paths: measured.append(paths) or {"choice": "plain"})
    monkeypatch.delenv(nb.SEARCH_ENV, raising=False)
    assert nb.available_paths() == ("lut", "plain")
    assert nb.search_path() == "plain" and measured == [("lut", "plain")]
    from sphlab.grid import make_grid

    with pytest.raises(ValueError, match="path: got 'block'; expected one of lut, plain or "
                                         "None .block needs numba's LLVM >= 19"):
        nb.NeighborSearch(make_grid(0, 1, 0, 1, 0.1), 0.1, 10, path="block")
    monkeypatch.setenv(nb.SEARCH_ENV, "block")
    with pytest.raises(ValueError, match="LLVM >= 19"):
        nb.search_path()


def test_a_real_measurement_is_a_valid_entry():
    import numba

    import sphlab.neighbors as nb

    threads = numba.get_num_threads()
    entry = nb.calibrate_search(n=2000, rounds=1, builds=1)
    assert entry["choice"] in nb.SEARCH_PATHS
    times = {p: entry[f"{p}_s"] for p in nb.SEARCH_PATHS}
    assert min(times.values()) > 0 and entry["n"] > 1000
    assert entry["choice"] == min(times, key=times.get)  # the fastest
    assert numba.get_num_threads() == threads  # restored after timing on one thread


# the forces' use of it


def test_the_forces_follow_the_override_and_refuse_a_bad_one(cache, monkeypatch):
    import sphlab.codepaths as ph

    monkeypatch.setattr(ph, "calibrate_forces", lambda: pytest.fail("measured"))
    for value in ph.FORCE_PATHS:
        monkeypatch.setenv(ph.FORCES_ENV, value)
        assert ph.forces_path() == value
    monkeypatch.setenv(ph.FORCES_ENV, "vector")
    with pytest.raises(ValueError, match="SPHLAB_FORCES: got 'vector'; expected blocks, "
                                         "pairs or auto"):
        ph.check_forces_setting()


def test_the_forces_follow_the_measurement(cache, monkeypatch):
    import sphlab.codepaths as ph

    monkeypatch.delenv(ph.FORCES_ENV, raising=False)
    monkeypatch.setattr(ph, "calibrate_forces", lambda: {"choice": "pairs"})
    assert ph.forces_path() == "pairs"
    assert json.loads(cache.read_text())[calibrate.cpu_key()]["forces"] == {
        "choice": "pairs", "choices": list(ph.FORCE_PATHS)}


def test_a_real_forces_measurement_is_a_valid_entry():
    import numba

    import sphlab.codepaths as ph

    threads = numba.get_num_threads()
    entry = ph.calibrate_forces(n=2000, rounds=1, calls=1)
    assert entry["choice"] in ph.FORCE_PATHS
    times = {p: entry[f"{p}_s"] for p in ph.FORCE_PATHS}
    assert min(times.values()) > 0 and entry["n"] > 1000
    assert entry["choice"] == min(times, key=times.__getitem__)
    assert numba.get_num_threads() == threads

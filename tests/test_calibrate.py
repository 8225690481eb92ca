"""The measured choice of search path: override, cache per CPU key, failure modes.

Only the logic is tested here, never the speed (the machine is shared)."""

import json

import pytest

from sphlab import calibrate


@pytest.fixture
def fake(monkeypatch, tmp_path):
    """calibrate with a fake measurement (counted) and its cache file in tmp_path."""
    calls = []
    answer = {"search": "plain"}

    def measure():
        calls.append(1)
        return {"search": answer["search"], "block_s": 1.0, "plain_s": 2.0}

    path = tmp_path / "cache" / calibrate.FILE_NAME
    monkeypatch.setattr(calibrate, "calibrate_search", measure)
    monkeypatch.setattr(calibrate, "cache_path", lambda: path)
    monkeypatch.setattr(calibrate, "_blocks_compile", lambda: True)
    monkeypatch.setattr(calibrate, "_memo", {})
    monkeypatch.delenv(calibrate.ENV, raising=False)
    return calls, answer, path


def test_measured_once_then_read_from_the_cache(fake, monkeypatch):
    calls, answer, path = fake
    answer["search"] = "block"
    assert calibrate.search_path() == "block"
    assert len(calls) == 1
    entry = json.loads(path.read_text())[calibrate.cpu_key()]
    assert entry["search"] == "block"
    monkeypatch.setattr(calibrate, "_memo", {})  # a new process
    answer["search"] = "plain"  # would be measured differently now: it is not measured
    assert calibrate.search_path() == "block"
    assert len(calls) == 1


def test_a_new_cpu_key_is_measured_and_the_others_kept(fake, monkeypatch):
    calls, answer, path = fake
    assert calibrate.search_path() == "plain"
    monkeypatch.setattr(calibrate, "cpu_key", lambda: "another CPU | numba 9")
    answer["search"] = "block"
    assert calibrate.search_path() == "block"
    data = json.loads(path.read_text())
    assert len(calls) == 2 and len(data) == 2
    assert data["another CPU | numba 9"]["search"] == "block"


@pytest.mark.parametrize("content", ["{not json", "[1, 2]", '{"KEY": {"search": "fast"}}',
                                     '{"KEY": 3}'])
def test_a_broken_or_foreign_cache_is_measured_again(fake, content):
    calls, _, path = fake
    path.parent.mkdir(parents=True)
    path.write_text(content.replace("KEY", calibrate.cpu_key()))
    assert calibrate.search_path() == "plain"
    assert len(calls) == 1
    assert json.loads(path.read_text())[calibrate.cpu_key()]["search"] == "plain"


def test_an_unwritable_cache_is_not_an_error(fake, monkeypatch, tmp_path):
    calls, _, _ = fake
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setattr(calibrate, "cache_path", lambda: blocker / calibrate.FILE_NAME)
    assert calibrate.search_path() == "plain"
    assert len(calls) == 1


@pytest.mark.parametrize("value, expected", [("plain", "plain"), ("block", "block"),
                                             ("BLOCK", "block"), (" plain ", "plain")])
def test_the_override_wins_and_measures_nothing(fake, monkeypatch, value, expected):
    calls, _, path = fake
    monkeypatch.setenv(calibrate.ENV, value)
    assert calibrate.search_path() == expected
    assert calls == [] and not path.exists()


@pytest.mark.parametrize("value", ["auto", ""])
def test_auto_measures(fake, monkeypatch, value):
    calls, _, _ = fake
    monkeypatch.setenv(calibrate.ENV, value)
    assert calibrate.search_path() == "plain" and len(calls) == 1


def test_a_bad_override_is_named(fake, monkeypatch):
    monkeypatch.setenv(calibrate.ENV, "fastest")
    with pytest.raises(ValueError, match="SPHLAB_SEARCH='fastest'; expected block, plain"):
        calibrate.search_path()


def test_without_the_compress_plain_and_block_refused(fake, monkeypatch):
    calls, _, _ = fake
    monkeypatch.setattr(calibrate, "_blocks_compile", lambda: False)
    assert calibrate.search_path() == "plain" and calls == []
    monkeypatch.setenv(calibrate.ENV, "block")
    with pytest.raises(ValueError, match="LLVM >= 19"):
        calibrate.search_path()


def test_the_search_follows_the_choice(fake, monkeypatch):
    from sphlab.grid import make_grid
    from sphlab.neighbors import NeighborSearch

    grid = make_grid(0, 1, 0, 1, 0.1)
    for value, compress in (("plain", False), ("block", True)):
        monkeypatch.setenv(calibrate.ENV, value)
        assert NeighborSearch(grid, 0.1, 10).compress is compress
    assert NeighborSearch(grid, 0.1, 10, compress=False).compress is False


def test_the_cache_sits_in_numbas_cache_dir_when_set(monkeypatch, tmp_path):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert calibrate.cache_path() == tmp_path / calibrate.FILE_NAME
    monkeypatch.setattr(config, "CACHE_DIR", "")
    assert calibrate.cache_path().parent.name in ("__pycache__", "sphlab")


def test_the_key_names_the_cpu_and_versions():
    import llvmlite
    import numba

    key = calibrate.cpu_key()
    assert calibrate.cpu_model() in key
    assert f"numba {numba.__version__}" in key and f"llvmlite {llvmlite.__version__}" in key


def test_a_real_measurement_is_a_valid_entry():
    import numba

    threads = numba.get_num_threads()
    entry = calibrate.calibrate_search(n=2000, rounds=1, builds=1)
    assert entry["search"] in calibrate.CHOICES
    assert entry["block_s"] > 0 and entry["plain_s"] > 0 and entry["n"] > 1000
    assert numba.get_num_threads() == threads  # restored after timing on one thread

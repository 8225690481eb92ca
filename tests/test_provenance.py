"""sphlab.provenance: versions, git commit, CPU, threads and date in every run record."""

import datetime as dt
import os
import re
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

import sphlab
from sphlab import provenance

ROOT = Path(__file__).resolve().parents[1]
HAVE_GIT = shutil.which("git") is not None


def _git(repo, *args):
    env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@example.org",
               GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@example.org")
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                          text=True, env=env).stdout.strip()


def test_versions_come_from_package_metadata():
    attrs = provenance.run_provenance()
    assert attrs["sphlab_version"] == sphlab.__version__ == version("sphlab")
    for name in ("numpy", "numba", "llvmlite", "xarray", "netCDF4"):
        assert attrs[f"{name}_version"] == version(name)
    assert attrs["python_version"] == ".".join(map(str, sys.version_info[:3]))
    assert all(isinstance(v, str | int) for v in attrs.values())
    assert not any("host" in key for key in attrs)


def test_cpu_threads_and_date():
    import netCDF4
    import numba

    attrs = provenance.run_provenance()
    assert attrs["cpu_model"] and attrs["cpu_model"] != "unknown"
    if Path("/proc/cpuinfo").exists():
        text = Path("/proc/cpuinfo").read_text()
        assert " ".join(attrs["cpu_model"].split()[:2]) in " ".join(text.split())
    assert 1 <= attrs["cpu_count"] <= (os.cpu_count() or 1)
    import llvmlite.binding as llvm

    assert attrs["cpu_target"] == (numba.config.CPU_NAME or llvm.get_host_cpu_name())
    assert f"{attrs['cpu_model']} (LLVM {attrs['cpu_target']})" in provenance.summary(attrs)
    assert provenance.target_text({"cpu_model": "X"}) == ""  # a record from before it
    assert attrs["numba_threads"] == numba.get_num_threads()
    assert attrs["netcdf_c_version"] == netCDF4.__netcdf4libversion__
    when = dt.datetime.strptime(attrs["date_created"], "%Y-%m-%dT%H:%M:%SZ")
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None)
    assert abs((now - when).total_seconds()) < 60


def test_numba_threads_follows_set_num_threads():
    import numba

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert provenance.run_provenance()["numba_threads"] == 1
    finally:
        numba.set_num_threads(before)


@pytest.mark.skipif(not HAVE_GIT, reason="git is not installed")
def test_git_commit_clean_dirty_untracked_and_outside(tmp_path):
    repo = tmp_path / "repo"
    (repo / "pkg").mkdir(parents=True)
    src = repo / "pkg" / "__init__.py"
    src.write_text("x = 1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "first")
    head = _git(repo, "rev-parse", "HEAD")
    assert re.fullmatch(r"[0-9a-f]{40}", head)
    assert provenance.git_commit(src) == head
    (repo / "notes.txt").write_text("untracked files do not make it dirty\n")
    assert provenance.git_commit(src) == head
    src.write_text("x = 2\n")
    assert provenance.git_commit(src) == head + "-dirty"
    # a file the checkout does not track (an installed copy inside a repository)
    other = repo / "venv" / "__init__.py"
    other.parent.mkdir()
    other.write_text("")
    assert provenance.git_commit(other) is None
    outside = tmp_path / "plain" / "__init__.py"
    outside.parent.mkdir()
    outside.write_text("")
    assert provenance.git_commit(outside) is None


def test_git_missing_gives_none(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no git on PATH
    assert provenance.git_commit() is None
    assert provenance.run_provenance()["git_commit"] == "none"


@pytest.mark.skipif(not HAVE_GIT, reason="git is not installed")
def test_git_commit_of_this_checkout():
    if subprocess.run(["git", "ls-files", "--error-unmatch", "src/sphlab/__init__.py"],
                      cwd=ROOT, capture_output=True).returncode != 0:
        pytest.skip("sphlab's source is not a git checkout here")
    if Path(sphlab.__file__).resolve().parent != (ROOT / "src" / "sphlab").resolve():
        pytest.skip("the sphlab imported is not this checkout's")
    head = _git(ROOT, "rev-parse", "HEAD")
    dirty = bool(_git(ROOT, "status", "--porcelain", "--untracked-files=no"))
    assert provenance.git_commit() == head + ("-dirty" if dirty else "")


def test_run_record_carries_provenance(tmp_path):
    import netCDF4

    out = tmp_path / "run.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.005"]), out)
    with netCDF4.Dataset(out) as ds:
        attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
    expected = provenance.run_provenance()
    for key in expected:
        assert key in attrs, key
    for key in ("sphlab_version", "git_commit", "numba_version", "llvmlite_version",
                "numpy_version", "xarray_version", "netCDF4_version", "cpu_model",
                "cpu_target"):
        assert attrs[key] == expected[key], key
    assert int(attrs["numba_threads"]) >= 1


def test_citation_and_license_agree_with_pyproject():
    import tomllib

    import yaml

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert cff["version"] == project["version"]  # one version, kept in step by this test
    assert cff["license"] == project["license"] == "MIT"
    assert cff["title"] and cff["message"] and cff["authors"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "Copyright (c) 2026 sphlab developers" in text


def test_source_digest_names_the_code_in_any_copy(tmp_path, monkeypatch):
    """The same sources give the same SHA-256 from another place (an install without
    git); any edit, or a file added, changes it."""
    import hashlib

    src = Path(provenance.__file__).resolve().parent
    copy = tmp_path / "site" / "sphlab"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "__pycache__").mkdir()  # compiled files are not the code
    (copy / "__pycache__" / "x.nbc").write_bytes(b"junk")
    monkeypatch.setattr(provenance, "__file__", str(copy / "provenance.py"))
    same = provenance.source_digest()
    monkeypatch.undo()
    assert same == provenance.source_digest()
    assert re.fullmatch(r"[0-9a-f]{64}", same)
    monkeypatch.setattr(provenance, "__file__", str(copy / "provenance.py"))
    with open(copy / "physics.py", "a") as fh:
        fh.write("\n# an edit\n")
    edited = provenance.source_digest()
    (copy / "extra.py").write_text("")
    added = provenance.source_digest()
    assert len({same, edited, added}) == 3
    # an independent digest of the files, for the rule (path, content) in path order
    h = hashlib.sha256()
    for f in sorted([*copy.rglob("*.py"), *copy.rglob("*.json")]):
        if "__pycache__" in f.parts:
            continue
        rel, data = f.relative_to(copy).as_posix().encode(), f.read_bytes()
        h.update(len(rel).to_bytes(8, "little") + rel + len(data).to_bytes(8, "little") + data)
    assert added == h.hexdigest()


def test_resume_and_extend_record_their_own_provenance(tmp_path, monkeypatch):
    """The history names the code and machine of every invocation that wrote frames."""
    import netCDF4
    from support import StopAt

    from sphlab.runner import Stopped, extend, simulate

    cfg = sphlab.load_config(None, ["particles.n_particles=100", "time.t_end=0.02",
                                    "time.checkpoint_every=3600"])
    out = tmp_path / "run.nc"
    with pytest.raises(Stopped):
        simulate(cfg, out, stop=StopAt(5))
    real = provenance.run_provenance
    monkeypatch.setattr(provenance, "run_provenance",
                        lambda: {**real(), "git_commit": "f" * 40, "cpu_model": "Other CPU"})
    simulate(cfg, out, resume=True)
    with netCDF4.Dataset(out) as ds:
        first_end = int(ds.getncattr("n_steps"))
    extend(out, ["time.t_end=0.03"])
    monkeypatch.undo()
    with netCDF4.Dataset(out) as ds:
        attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
    created, resumed, extended = attrs["history"].splitlines()
    assert "created" in created
    assert "resumed at step 5" in resumed and "extended" in extended
    for line in (resumed, extended):
        assert f"git {'f' * 40}" in line and "Other CPU" in line, line
        assert provenance.source_digest()[:16] in line and "threads" in line
    assert f"from step {first_end} (" in extended and int(attrs["n_steps"]) > first_end
    assert attrs["git_commit"] != "f" * 40  # the creating invocation's, kept
    assert attrs["sphlab_source_sha256"] == provenance.source_digest()

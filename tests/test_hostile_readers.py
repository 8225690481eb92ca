"""Hostile input to the readers of run records (info, snapshot, export): records that
pass for netCDF but not for a run record, outputs that are the input, names without a
stem, empty and missing paths. Each case exits with the promised code and one clear line
naming the file, variable or attribute (no traceback) and leaves nothing on disk.

The CLI runs in a subprocess, as in tests/test_hostile.py, so that a traceback is seen
as printed; the failure-cleanup cases of export run in-process (a patched writer).
"""

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import meshio
import netCDF4
import numpy as np
import pytest
import xarray as xr
from support import check_refused

import sphlab
from sphlab.cli import main

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")


def cli(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "sphlab", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def tree(folder: Path) -> dict:
    """relative name -> (file type, size, content) of everything inside ``folder``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        data = p.read_bytes() if stat.S_ISREG(st.st_mode) else os.readlink(p) \
            if stat.S_ISLNK(st.st_mode) else b""
        out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), st.st_size, data)
    return out


def _copy_with(src: Path, dst: Path, change) -> None:
    """``dst``: the record ``src`` opened with xarray, changed by ``change(ds)``, re-saved."""
    with xr.open_dataset(src, decode_times=False) as ds:
        ds = change(ds.load())
        ds.to_netcdf(dst)


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    folder = tmp_path_factory.mktemp("records")
    run = folder / "run.nc"
    sphlab.simulate(sphlab.load_config(CONFIG, ["particles.n_particles=120",
                                                "time.t_end=0.02"]), run)
    shutil.copy(run, folder / "nog.nc")
    with netCDF4.Dataset(folder / "nog.nc", "a") as ds:
        ds.delncattr("g")
    shutil.copy(run, folder / "gtext.nc")
    with netCDF4.Dataset(folder / "gtext.nc", "a") as ds:
        ds.setncattr("g", "down")
    shutil.copy(run, folder / "flatdomain.nc")
    with netCDF4.Dataset(folder / "flatdomain.nc", "a") as ds:
        ds.setncattr("domain", np.array([0.0, 0.0, 0.0, 1.0]))
    shutil.copy(run, folder / "badobstacles.nc")
    with netCDF4.Dataset(folder / "badobstacles.nc", "a") as ds:
        ds.setncattr("obstacles", '[{"type": "disc", "x": 0.5}]')
    _copy_with(run, folder / "transposed.nc", lambda ds: ds.transpose("time", "particle"))

    def rho_transposed(ds):
        ds["rho"] = ds["rho"].transpose("time", "particle")
        return ds

    _copy_with(run, folder / "rhoT.nc", rho_transposed)

    def text(name):
        def change(ds):
            ds[name] = ds[name].astype(str)
            return ds
        return change

    _copy_with(run, folder / "strx.nc", text("x"))
    _copy_with(run, folder / "strmass.nc", text("mass"))
    (folder / "empty.nc").write_bytes(b"")
    return folder


@pytest.fixture
def scratch(records, tmp_path):
    for p in records.iterdir():
        shutil.copy(p, tmp_path / p.name)
    (tmp_path / "adir.nc").mkdir()
    return tmp_path


# (id, arguments, exit code, words the one-line message must contain)
BAD_RECORDS = [
    ("info-no-g", ["info", "nog.nc"], 1, ["nog.nc", "'g'", "two finite numbers"]),
    ("info-g-text", ["info", "gtext.nc"], 1, ["'g'", "'down'", "two finite numbers"]),
    ("info-transposed", ["info", "transposed.nc"], 1,
     ["transposed.nc", "'x'", "('time', 'particle')", "expected ('particle', 'time')"]),
    ("info-rho-transposed", ["info", "rhoT.nc"], 1, ["'rho'", "('time', 'particle')"]),
    ("snapshot-transposed", ["snapshot", "transposed.nc", "-o", "fig.png"], 1,
     ["'x'", "('time', 'particle')"]),
    ("export-transposed", ["export", "transposed.nc", "-o", "out/vtk"], 1,
     ["transposed.nc", "'x'", "('time', 'particle')", "expected ('particle', 'time')"]),
    ("export-rho-transposed", ["export", "rhoT.nc", "-o", "out"], 1,
     ["'rho'", "('time', 'particle')"]),
    ("export-string-x", ["export", "strx.nc", "-o", "out/vtk"], 1,
     ["strx.nc", "'x'", "type str", "float or integer"]),
    ("export-string-mass", ["export", "strmass.nc", "-o", "out"], 1,
     ["'mass'", "type str", "float or integer"]),
    ("info-string-x", ["info", "strx.nc"], 1, ["'x'", "type str"]),
    ("snapshot-string-x", ["snapshot", "strx.nc", "-o", "fig.png"], 1, ["'x'", "type str"]),
    ("snapshot-flat-domain", ["snapshot", "flatdomain.nc", "-o", "fig.png"], 1,
     ["'domain'", "xmin < xmax"]),
    ("snapshot-bad-obstacles", ["snapshot", "badobstacles.nc", "-o", "fig.png"], 1,
     ["'obstacles'", "disc"]),
    ("info-empty-file", ["info", "empty.nc"], 1, ["empty.nc", "empty file (0 bytes)"]),
    ("snapshot-empty-file", ["snapshot", "empty.nc", "-o", "fig.png"], 1,
     ["empty.nc", "0 bytes"]),
    ("export-empty-file", ["export", "empty.nc", "-o", "out/vtk"], 1, ["empty.nc", "0 bytes"]),
    ("info-directory", ["info", "adir.nc"], 2, ["adir.nc", "a directory", "run record file"]),
    ("snapshot-directory", ["snapshot", "adir.nc", "-o", "fig.png"], 2,
     ["adir.nc", "a directory"]),
    ("export-directory", ["export", "adir.nc", "-o", "out"], 2, ["adir.nc", "a directory"]),
]


@pytest.mark.parametrize("case", BAD_RECORDS, ids=[c[0] for c in BAD_RECORDS])
def test_readers_refuse_bad_records(case, scratch):
    _, args, code, words = case
    before = tree(scratch)
    proc = cli(*args, cwd=scratch)
    check_refused(proc, code, *words)
    assert tree(scratch) == before, "nothing written (no empty output directory either)"


def test_the_records_that_the_readers_refuse_are_still_fine_where_unused(scratch):
    """export reads no attribute: a record without 'g' exports; a sound record passes all."""
    proc = cli("export", "nog.nc", "-o", "vtk", cwd=scratch)
    assert proc.returncode == 0, proc.stderr
    for args in (["info", "run.nc"], ["snapshot", "run.nc", "-o", "fig.png", "--times", "0"],
                 ["export", "run.nc", "-o", "."]):  # into the record's own directory
        proc = cli(*args, cwd=scratch)
        assert proc.returncode == 0, (args, proc.stderr)
    assert (scratch / "run.pvd").is_file() and (scratch / "fig.png").is_file()
    with netCDF4.Dataset(scratch / "run.nc") as ds:  # the input is still the record
        assert "x" in ds.variables


def _stem_input(folder: Path, records: Path) -> None:
    (folder / "run.pvd").write_bytes((records / "run.nc").read_bytes())


@pytest.mark.parametrize("layout", ["input-named-pvd", "hard-link-as-frame",
                                    "symlink-as-pvd", "symlinked-input-as-pvd"])
def test_export_refuses_to_overwrite_its_input(layout, records, tmp_path):
    data = (records / "run.nc").read_bytes()
    out = tmp_path / "out"
    out.mkdir()
    if layout == "input-named-pvd":  # cp run.nc run.pvd; sphlab export run.pvd -o .
        (out / "run.pvd").write_bytes(data)
        args, cwd = ["export", "run.pvd", "-o", "."], out
    elif layout == "hard-link-as-frame":  # the input under a frame file's name
        (tmp_path / "run.nc").write_bytes(data)
        os.link(tmp_path / "run.nc", out / "run_0001.vtu")
        args, cwd = ["export", "run.nc", "-o", "out"], tmp_path
    elif layout == "symlink-as-pvd":  # out/run.pvd is a link to the input
        (tmp_path / "run.nc").write_bytes(data)
        os.symlink(tmp_path / "run.nc", out / "run.pvd")
        args, cwd = ["export", "run.nc", "-o", "out"], tmp_path
    else:  # the input is a link whose target is the .pvd export would write
        (out / "run.pvd").write_bytes(data)
        os.symlink(out / "run.pvd", tmp_path / "run.nc")
        args, cwd = ["export", "run.nc", "-o", "out"], tmp_path
    before = tree(tmp_path)
    proc = cli(*args, cwd=cwd)
    check_refused(proc, 2, "input record", "overwrite")
    assert tree(tmp_path) == before, "nothing written, the input untouched"


def test_export_refuses_a_target_that_is_not_a_regular_file(records, tmp_path):
    shutil.copy(records / "run.nc", tmp_path / "run.nc")
    (tmp_path / "out" / "run.pvd").mkdir(parents=True)
    before = tree(tmp_path)
    proc = cli("export", "run.nc", "-o", "out", cwd=tmp_path)
    check_refused(proc, 2, "run.pvd", "not a regular file")
    assert tree(tmp_path) == before


def test_export_refuses_an_empty_output_path(records, tmp_path):
    shutil.copy(records / "run.nc", tmp_path / "run.nc")
    before = tree(tmp_path)
    proc = cli("export", "run.nc", "-o", "", cwd=tmp_path)
    check_refused(proc, 2, "--output", "empty path")
    assert tree(tmp_path) == before


def test_export_refuses_frame_names_over_255_bytes(records, tmp_path):
    name = "r" * 250 + ".nc"  # a legal name; r..r_0000.vtu would be 259 bytes
    shutil.copy(records / "run.nc", tmp_path / name)
    before = tree(tmp_path)
    proc = cli("export", name, "-o", "vtk", cwd=tmp_path)
    check_refused(proc, 2, "259 bytes", "255")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("output", [".png", ".PDF", "sub/.png"])
def test_snapshot_refuses_a_name_without_a_stem(output, records, tmp_path):
    shutil.copy(records / "run.nc", tmp_path / "run.nc")
    (tmp_path / "sub").mkdir()
    before = tree(tmp_path)
    proc = cli("snapshot", "run.nc", "-o", output, cwd=tmp_path)
    check_refused(proc, 2, repr(output), "no name before the extension", ".png or .pdf")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("fault", [OSError, ValueError, KeyboardInterrupt])
def test_a_failed_snapshot_removes_the_directories_it_made(fault, records, tmp_path,
                                                           monkeypatch, capsys):
    """snapshot makes a missing parent directory (README), and removes what it made when
    the figure is then not written; a directory that existed is kept."""
    import sphlab.plotting

    def failing(*args, **kwargs):
        raise fault(28, "No space left on device") if fault is OSError else fault("boom")

    monkeypatch.setattr(sphlab.plotting, "plot_snapshots", failing)
    run = str(records / "run.nc")
    (tmp_path / "kept").mkdir()
    for out in (tmp_path / "a" / "b" / "fig.png", tmp_path / "kept" / "new" / "fig.pdf"):
        if fault is OSError:
            assert main(["snapshot", run, "-o", str(out), "--times", "0"]) == 1
            assert "cannot write" in capsys.readouterr().err
        elif fault is KeyboardInterrupt:
            assert main(["snapshot", run, "-o", str(out), "--times", "0"]) == 130
        else:
            with pytest.raises(ValueError):
                main(["snapshot", run, "-o", str(out), "--times", "0"])
    assert [p.name for p in tmp_path.iterdir()] == ["kept"]
    assert list((tmp_path / "kept").iterdir()) == []
    # a refused record makes no directory either
    proc = cli("snapshot", str(records / "strx.nc"), "-o", "no/such/fig.png", cwd=tmp_path)
    check_refused(proc, 1, "'x'")
    assert [p.name for p in tmp_path.iterdir()] == ["kept"]


@pytest.mark.parametrize("fault", [OSError, KeyboardInterrupt])
def test_a_failed_export_removes_the_directories_it_made(fault, records, tmp_path,
                                                         monkeypatch, capsys):
    real = meshio.vtu.write
    calls = {"n": 0}

    def failing(path, mesh, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise fault(28, "No space left on device") if fault is OSError else fault()
        real(path, mesh, **kw)

    monkeypatch.setattr(meshio.vtu, "write", failing)
    made = tmp_path / "a" / "b" / "vtk"
    code, words = (1, "cannot write") if fault is OSError else (130, "interrupted")
    assert main(["export", str(records / "run.nc"), "-o", str(made)]) == code
    assert words in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [], "the directories export made are gone"
    kept = tmp_path / "mine"  # a directory that existed is kept, with what it held
    kept.mkdir()
    (kept / "notes.txt").write_text("the user's own file")
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder in (kept, empty):
        calls["n"] = 0
        assert main(["export", str(records / "run.nc"), "-o", str(folder)]) == code
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "mine"]
    assert [p.name for p in kept.iterdir()] == ["notes.txt"] and list(empty.iterdir()) == []


def test_snapshot_refuses_more_times_than_panels(tmp_path):
    """251 times took 3.5 minutes for a figure 550 inches wide: refused at once, with
    the count and the cap; 16 times (the cap) are drawn."""
    from sphlab.cli import MAX_SNAPSHOT_TIMES

    record = tmp_path / "r.nc"
    run = subprocess.run([sys.executable, "-m", "sphlab", "run", str(ROOT / "config" /
                          "scenarios" / "dam_break.yaml"), "-o", str(record), "--quiet",
                          "--set", "particles.n_particles=100", "--set", "time.t_end=0.01"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    times = [str(0.001 * i) for i in range(MAX_SNAPSHOT_TIMES + 1)]
    proc = subprocess.run([sys.executable, "-m", "sphlab", "snapshot", str(record), "-o",
                           str(tmp_path / "f.png"), "--times", *times],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"--times: got {MAX_SNAPSHOT_TIMES + 1} times; expected at most 16" in proc.stderr
    assert not (tmp_path / "f.png").exists()
    proc = subprocess.run([sys.executable, "-m", "sphlab", "snapshot", str(record), "-o",
                           str(tmp_path / "f.png"), "--times", *times[:-1]],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and (tmp_path / "f.png").stat().st_size > 0, proc.stderr

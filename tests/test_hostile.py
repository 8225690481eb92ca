"""Hostile input and faults: each case exits with the promised code and one clear line
naming the key or the file, prints no traceback, leaves no file behind, overwrites
nothing and ends within its time bound.

The corpus runs the CLI in a subprocess (as a user would, so a hang is caught by the
timeout and a traceback is seen as printed); the signal trials send SIGINT and SIGTERM at
random times during frequent frame writes, singly and twice in a row.
"""

import os
import random
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import check_refused

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
TINY = ["--set", "particles.n_particles=120", "--set", "time.t_end=0.02"]


def sphlab(*args, cwd, timeout=60, input_=None):
    return subprocess.run([sys.executable, "-m", "sphlab", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, input=input_)


def snapshot_tree(folder: Path) -> dict:
    """name -> (kind, size, mtime_ns, content hash of small files) of everything inside."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        data = p.read_bytes() if stat.S_ISREG(st.st_mode) and st.st_size < 2**20 else b""
        out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), st.st_size, hash(data))
    return out


@pytest.fixture
def scratch(tmp_path):
    (tmp_path / "cfg.yaml").write_text(Path(CONFIG).read_text())
    (tmp_path / "existing.nc").write_bytes(b"precious")
    return tmp_path


# (id, extra args, exit code, words the one-line message must contain)
RUN_CASES = [
    ("output-is-config", ["-o", "cfg.yaml"], 2, ["-o/--output", "inputs"]),
    ("output-empty", ["-o", ""], 2, ["empty path"]),
    ("output-trailing-slash", ["-o", "newdir/"], 2, ["directory path"]),
    ("output-is-directory", ["-o", "adir"], 2, ["a directory"]),
    ("output-is-fifo", ["-o", "fifo"], 2, ["a FIFO"]),
    ("output-is-device", ["-o", "null"], 2, ["device"]),
    ("output-name-too-long", ["-o", "n" * 256 + ".nc"], 2, ["259 bytes", "255"]),
    ("t_end-huge", ["-o", "o.nc", "--set", "time.t_end=1e12"], 2, ["time.t_end", "--max-steps"]),
    ("dt-tiny", ["-o", "o.nc", "--set", "time.dt=1e-12"], 2, ["time.dt", "--max-steps"]),
    ("micrometre-domain", ["-o", "o.nc", "--set", "domain.xmax=1e-6", "--set",
                           "domain.ymax=1e-6", "--set", "dam_break.width=5e-7", "--set",
                           "dam_break.height=5e-7"], 2, ["steps", "--max-steps"]),
    ("kappa-1e308", ["-o", "o.nc", "--set", "physics.kappa=1e308"], 2, ["physics.kappa"]),
    ("save_every-1e23", ["-o", "o.nc", "--set", "time.save_every=1e23"], 2,
     ["time.save_every"]),
    ("energy_every-1e23", ["-o", "o.nc", "--set", "stability.energy_every=1e23"], 2,
     ["stability.energy_every"]),
    ("gravity-1e308", ["-o", "o.nc", "--set", "physics.gravity=[1e308,1e308]"], 2,
     ["physics.gravity"]),
    ("domain-1e308", ["-o", "o.nc", "--set", "domain.xmin=-1e308", "--set",
                      "domain.xmax=1e308"], 2, ["domain.xmax"]),
    ("n_particles-1e9", ["-o", "o.nc", "--set", "particles.n_particles=1e9"], 2,
     ["particles.n_particles", "--max-memory-gb"]),
    ("n_particles-1e20", ["-o", "o.nc", "--set", "particles.n_particles=1e20"], 2,
     ["particles.n_particles"]),
    ("spacing-tiny", ["-o", "o.nc", "--set", "particles.spacing=1e-7"], 2,
     ["particles.spacing"]),
    ("masses-overflow", ["-o", "o.nc", "--set", "fluids.0.rho0=1e308", "--set",
                         "domain.xmax=100", "--set", "domain.ymax=100", "--set",
                         "dam_break.width=50", "--set", "dam_break.height=80", "--set",
                         "particles.n_particles=100"], 2, ["fluids", "finite"]),
    ("unicode-digit-index", ["-o", "o.nc", "--set", "fluids.\u00b2.rho0=3"], 2, ["fluids"]),
    ("arabic-digit-index", ["-o", "o.nc", "--set", "fluids.\u0661.rho0=3"], 2, ["fluids"]),
    ("record-too-large", ["-o", "o.nc", "--set", "time.save_every=1", "--set",
                          "time.t_end=5", "--max-output-gb", "0.001"], 2,
     ["time.save_every", "--max-output-gb"]),
    ("memory-limit", ["-o", "o.nc", "--max-memory-gb", "0.01"], 2, ["--max-memory-gb"]),
    ("steps-limit", ["-o", "o.nc", "--max-steps", "3"], 2, ["--max-steps"]),
    ("bad-limit", ["-o", "o.nc", "--max-steps", "0"], 2, ["--max-steps"]),
    ("bad-threads", ["-o", "o.nc", "--threads", "0"], 2, ["--threads"]),
    ("spacing-named-with-its-value", ["-o", "o.nc", "--set", "particles.spacing=1e-9"], 2,
     ["particles.spacing: got 1e-09", "1e+18 particles"]),
    ("steps-counted-beyond-int", ["-o", "o.nc", "--set", "time.dt=1e-300"], 2,
     ["time.dt", "needs 1e+300"]),
    ("spacing-squared-underflows", ["-o", "o.nc", "--set", "particles.spacing=1e-300"], 2,
     ["particles.spacing: got 1e-300", "more than 1e308 particles"]),
    ("shaking-faster-than-dt-samples", ["-o", "o.nc", "--set", "forcing.shake_amplitude=[3, 0]",
                                        "--set", "forcing.shake_frequency=1e308"], 2,
     ["forcing.shake_frequency: got 1e+308", "less than 1/(2 dt)"]),
    ("output-with-a-backslash", ["-o", "x\\y.nc"], 2,
     ["expected a path without '\\'", "netCDF library refuses"]),
    ("output-is-a-link", ["-o", "link.nc"], 2, ["'link.nc' is a symbolic link", "existing.nc"]),
    ("output-is-a-dangling-link", ["-o", "dangling.nc"], 2,
     ["'dangling.nc' is a symbolic link", "nowhere.nc"]),
    ("partial-is-a-fifo", ["-o", "side.nc", "--resume"], 2,
     ["'side.nc.partial'", "is a FIFO", "regular file or nothing"]),
    ("checkpoint-is-a-link", ["-o", "side.nc", "--resume"], 2,
     ["'side.nc.checkpoint'", "is a symbolic link"]),
    ("huge-int-in-set", ["-o", "o.nc", "--set", "physics.kappa=" + "9" * 5000], 2,
     ["physics.kappa", "cannot read"]),
]


@pytest.mark.parametrize("case", RUN_CASES, ids=[c[0] for c in RUN_CASES])
def test_run_refuses(case, scratch):
    _, extra, code, words = case
    (scratch / "adir").mkdir()
    os.mkfifo(scratch / "fifo")
    os.mknod(scratch / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    (scratch / "link.nc").symlink_to("existing.nc")
    (scratch / "dangling.nc").symlink_to("nowhere.nc")
    if case[0] == "partial-is-a-fifo":  # a FIFO blocks whoever opens it: --resume hung
        os.mkfifo(scratch / "side.nc.partial")
    if case[0] == "checkpoint-is-a-link":
        (scratch / "side.nc.checkpoint").symlink_to("/etc/passwd")
    before = snapshot_tree(scratch)
    t0 = time.perf_counter()
    proc = sphlab("run", "cfg.yaml", *extra, cwd=scratch, timeout=120)
    assert time.perf_counter() - t0 < 120
    if case[0] == "bad-limit":  # argparse's own usage message: two lines, exit 2
        assert proc.returncode == 2 and "--max-steps" in proc.stderr
        assert "Traceback" not in proc.stderr
    else:
        check_refused(proc, code, *words)
    assert snapshot_tree(scratch) == before, "nothing written, nothing overwritten"


CONFIG_FILES = [
    ("not-utf8", b"scenario: dam_break\nphysics:\n  kappa: 1\xff0\n", ["cfg.yaml", "UTF-8"]),
    ("billion-laughs", (
        b"a: &a [x, x, x, x, x, x, x, x, x, x]\n"
        + b"".join(f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
                   .encode() for p, c in zip("abcdefgh", "bcdefghi"))
        + b"physics:\n  kappa: *i\n"), ["expanding"]),
    ("kappa-nested-alias", (
        b"physics:\n  kappa: [&a [1, 2, 3, 4, 5, 6, 7, 8], *a, *a, *a, *a]\n"),
     ["physics.kappa"]),
    ("not-yaml", b"physics: [unclosed\n", ["cfg.yaml", "valid YAML"]),
    ("top-level-list", b"- 1\n- 2\n", ["mapping"]),
    ("unknown-key", b"physics:\n  kapa: 3\n", ["physics.kapa"]),
    ("huge-polygon-value", ("obstacles:\n  - {type: polygon, points: ["
                            + ", ".join(f"[{i}, {i % 7}]" for i in range(3000))
                            + "]}\n").encode(), ["obstacles.0", "..."]),
    ("nested-5000-deep", ("physics: " + "[" * 5000 + "]" * 5000 + "\n").encode(),
     ["cfg.yaml", "nested"]),
    ("nested-100-deep", ("physics: " + "[" * 100 + "]" * 100 + "\n").encode(),
     ["cfg.yaml", "nested more than 64"]),
    ("int-of-5000-digits", ("particles: {n_particles: " + "9" * 5000 + "}\n").encode(),
     ["cfg.yaml", "cannot read"]),
    ("key-twice-in-a-section", b"time:\n  t_end: 0.05\n  t_end: 0.1\n",
     ["cfg.yaml, line 3: got 't_end'", "each key once", "line 2 too"]),
    ("section-twice", b"walls: {beta: 0.5}\nphysics: {kappa: 3}\nwalls: {beta: 0.7}\n",
     ["cfg.yaml, line 3: got 'walls'", "line 1 too"]),
]


@pytest.mark.parametrize("case", CONFIG_FILES, ids=[c[0] for c in CONFIG_FILES])
def test_hostile_config_files(case, scratch):
    _, content, words = case
    (scratch / "cfg.yaml").write_bytes(content)
    before = snapshot_tree(scratch)
    proc = sphlab("run", "cfg.yaml", "-o", "o.nc", cwd=scratch, timeout=60)
    check_refused(proc, 2, *words)
    assert snapshot_tree(scratch) == before


def test_polygon_of_20000_vertices_validates_fast(scratch):
    """The simplicity test of a 20,000-vertex polygon (hashed segment test) stays fast."""
    import math

    n = 20000
    pts = [[0.5 + 0.2 * math.cos(2 * math.pi * i / n), 0.5 + 0.2 * math.sin(2 * math.pi * i / n)]
           for i in range(n)]
    from sphlab.geometry import polygon_defect

    t0 = time.perf_counter()
    assert polygon_defect(pts) == ""
    pts[n // 2] = pts[n // 2 + 3]  # a vertex moved onto another: the polygon touches itself
    assert polygon_defect(pts) != ""
    assert time.perf_counter() - t0 < 30  # all pairs took > 60 s


INFO_SNAPSHOT = [
    ("info-no-dt", ["info", "nodt.nc"], 1, ["nodt.nc", "dt"]),
    ("info-not-netcdf", ["info", "existing.nc"], 1, ["existing.nc", "not a sphlab run record"]),
    ("info-missing", ["info", "nothere.nc"], 2, ["nothere.nc"]),
    ("snapshot-zero-frames", ["snapshot", "zero.nc", "-o", "fig.png"], 1, ["no saved frames"]),
    ("snapshot-bad-domain", ["snapshot", "baddomain.nc", "-o", "fig.png"], 1, ["domain"]),
    ("snapshot-onto-dir", ["snapshot", "run.nc", "-o", "adir.png"], 2, ["a directory"]),
    ("snapshot-onto-input", ["snapshot", "rec.png", "-o", "rec.png"], 2, ["inputs"]),
]


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    folder = tmp_path_factory.mktemp("records")
    proc = sphlab("run", CONFIG, "-o", "run.nc", "--quiet", *TINY, cwd=folder, timeout=300)
    assert proc.returncode == 0, proc.stderr
    import netCDF4

    for name, change in (("nodt.nc", "nodt"), ("zero.nc", "zero"), ("baddomain.nc", "dom")):
        with netCDF4.Dataset(folder / "run.nc") as src, \
                netCDF4.Dataset(folder / name, "w") as dst:
            dst.setncatts({k: v for k, v in src.__dict__.items()
                           if not (change == "nodt" and k == "dt")})
            if change == "dom":
                dst.setncattr("domain", "left, right")
            for dim, d in src.dimensions.items():
                dst.createDimension(dim, None if d.isunlimited() else len(d))
            for vname, var in src.variables.items():
                out = dst.createVariable(vname, var.dtype, var.dimensions)
                out.setncatts(var.__dict__)
                if change != "zero" or "time" not in var.dimensions:
                    out[:] = var[:]
    return folder


@pytest.mark.parametrize("case", INFO_SNAPSHOT, ids=[c[0] for c in INFO_SNAPSHOT])
def test_info_and_snapshot_refuse(case, records, tmp_path):
    _, args, code, words = case
    for p in records.iterdir():
        (tmp_path / p.name).write_bytes(p.read_bytes())
    (tmp_path / "existing.nc").write_bytes(b"precious")
    (tmp_path / "rec.png").write_bytes((records / "run.nc").read_bytes())
    (tmp_path / "adir.png").mkdir()
    before = snapshot_tree(tmp_path)
    proc = sphlab(*args, cwd=tmp_path)
    check_refused(proc, code, *words)
    assert snapshot_tree(tmp_path) == before


def test_info_into_a_closed_pipe(records):
    proc = subprocess.run(f"{sys.executable} -m sphlab info run.nc | head -c1", shell=True,
                          cwd=records, capture_output=True, text=True, timeout=60)
    assert proc.stdout == records.joinpath("run.nc").name[0]
    assert proc.stderr == ""


def test_full_disk_is_named(tmp_path):
    """A record that does not fit a tiny file system: exit 1, 'full', nothing left."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mnt)],
                        capture_output=True)
    if ok.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    try:
        proc = sphlab("run", CONFIG, "-o", str(mnt / "o.nc"), "--quiet", "--set",
                      "particles.n_particles=900", "--set", "time.t_end=0.3", "--set",
                      "time.save_every=1", cwd=tmp_path, timeout=300)
        # refused up front (the estimate passes the free space) or stopped when full
        assert proc.returncode in (1, 2), proc.stderr
        assert "Traceback" not in proc.stderr
        assert "full" in proc.stderr or "fits on the disk" in proc.stderr
        assert list(mnt.iterdir()) == []
        proc = sphlab("run", CONFIG, "-o", str(mnt / "o.nc"), "--quiet", "--set",
                      "particles.n_particles=900", "--set", "time.t_end=0.3", "--set",
                      "time.save_every=1", "--max-output-gb", "1", cwd=tmp_path, timeout=300)
        assert proc.returncode in (1, 2) and "Traceback" not in proc.stderr
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_legal_long_file_name_is_written(tmp_path):
    name = "r" * 251 + ".nc"  # 254 bytes: legal; its temporary name must be legal too
    proc = sphlab("run", CONFIG, "-o", name, "--quiet", *TINY, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(tmp_path)) == [name]


def _trial(folder: Path, sig: int, double: bool, rng: random.Random) -> tuple[int, list]:
    out = folder / "run.nc"
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", CONFIG, "-o", str(out),
                             "--threads", "1", "--quiet", "--set", "particles.n_particles=200",
                             "--set", "time.save_every=1", "--set", "time.t_end=2"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not any(p.name.endswith(".tmp") for p in folder.iterdir()):
        assert time.time() < deadline and proc.poll() is None, "the run never started"
        time.sleep(0.02)
    time.sleep(rng.uniform(0.0, 1.0))  # somewhere among the frame writes
    proc.send_signal(sig)
    if double:
        time.sleep(0.005)
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert "Traceback" not in err, err
    return proc.returncode, sorted(os.listdir(folder))


@pytest.mark.slow
def test_signals_always_stop_the_run(tmp_path):
    """24 trials: SIGINT and SIGTERM, single and double, at random times during frame
    writes. Every one exits 128 + the signal and leaves nothing."""
    rng = random.Random(12)
    results = []
    for i in range(24):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        double = (i // 2) % 2 == 1
        folder = tmp_path / f"t{i}"
        folder.mkdir()
        code, left = _trial(folder, sig, double, rng)
        results.append((sig, double, code, left))
    bad = [r for r in results if r[2] != 128 + r[0] or r[3]]
    assert not bad, bad


@pytest.mark.slow
def test_sighup_stops_the_run(tmp_path):
    code, left = _trial(tmp_path, signal.SIGHUP, False, random.Random(3))
    assert code == 128 + signal.SIGHUP and left == []


@pytest.mark.parametrize("kind", ["fifo", "device", "directory", "too-large"])
def test_a_config_that_is_not_an_ordinary_file_is_refused_unread(kind, scratch):
    """/dev/zero would be read without end and a FIFO would block: both are refused at
    once, as is a directory and a file above the size cap."""
    from sphlab.load import MAX_CONFIG_BYTES

    name = {"fifo": "cfg.fifo", "device": "/dev/zero", "directory": "adir",
            "too-large": "big.yaml"}[kind]
    if kind == "fifo":
        os.mkfifo(scratch / name)
    elif kind == "directory":
        (scratch / name).mkdir()
    elif kind == "too-large":
        (scratch / name).write_bytes(b"# " + b"x" * MAX_CONFIG_BYTES + b"\n")
    before = snapshot_tree(scratch)
    proc = sphlab("run", name, "-o", "o.nc", *TINY, cwd=scratch, timeout=60)
    words = {"too-large": ["big.yaml", "bytes"], "directory": ["adir"]}.get(
        kind, [name, "not a regular file"])
    check_refused(proc, 2, *words)
    assert snapshot_tree(scratch) == before


def test_a_source_too_fast_to_emit_is_refused_and_a_fast_one_is_recorded(tmp_path):
    """An inflow of 1e300 m/s would need more rows in one step than a float can count
    (the emission loop never ended): refused, naming the key. At 50 m/s the run breaks
    the CFL limit and is recorded as unstable."""
    tunnel = str(ROOT / "config" / "scenarios" / "tunnel.yaml")
    small = ["--set", "particles.n_particles=200", "--set", "time.t_end=0.05"]
    proc = sphlab("run", tunnel, "-o", "t.nc", *small, "--set", "tunnel.inflow_speed=1e300",
                  cwd=tmp_path, timeout=60)
    check_refused(proc, 2, "tunnel.inflow_speed: got 1e+300", "particle slots")
    assert not list(tmp_path.iterdir())
    proc = sphlab("run", tunnel, "-o", "t.nc", *small, "--set", "tunnel.inflow_speed=50",
                  cwd=tmp_path, timeout=120)
    assert proc.returncode == 3 and "cfl" in proc.stderr, proc.stderr


@pytest.mark.parametrize("suffix", [".partial", ".checkpoint"])
def test_a_config_named_as_a_side_file_of_the_output_is_kept(suffix, scratch):
    """A run writes (and removes) <output>.partial and <output>.checkpoint: a config of
    that name is one of its inputs, so the run is refused and the config kept."""
    name = "o.nc" + suffix
    (scratch / name).write_text(Path(CONFIG).read_text())
    before = snapshot_tree(scratch)
    proc = sphlab("run", name, "-o", "o.nc", *TINY, "--set", "time.checkpoint_every=100",
                  cwd=scratch)
    check_refused(proc, 2, repr(name), "inputs")
    assert snapshot_tree(scratch) == before


@pytest.mark.parametrize("double", [False, True])
def test_a_stopped_run_removes_the_directories_it_made(tmp_path, double):
    """`-o new/sub/run.nc` makes new/sub; a run stopped by SIGINT (once, or twice: the
    at-once exit) leaves neither; a finished one keeps them."""
    out = tmp_path / "new" / "sub" / "run.nc"
    proc = subprocess.Popen([sys.executable, "-m", "sphlab", "run", CONFIG, "-o", str(out),
                             "--threads", "1", "--quiet", "--set", "particles.n_particles=200",
                             "--set", "time.save_every=1", "--set", "time.t_end=2"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out.parent.exists() and any(p.name.endswith(".tmp")
                                           for p in out.parent.iterdir())):
        assert time.time() < deadline and proc.poll() is None, "the run never started"
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    if double:
        time.sleep(0.005)
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert not (tmp_path / "new").exists()
    done = sphlab("run", CONFIG, "-o", str(out), *TINY, cwd=tmp_path)
    assert done.returncode == 0 and out.exists(), done.stderr


@pytest.mark.parametrize("override, key, said", [
    ("physics.muu=0.1", "physics.muu", "(did you mean 'physics.mu'?)"),
    ("particles.n_particle=10", "particles.n_particle", "(did you mean 'particles.n_particles'?)"),
    ("partcles.n_particles=10", "partcles", "(did you mean 'particles'?)"),
    ("fluids.1.rho0=2000", "fluids.1", "the list has 1 entry: to add one, give the whole "
                                       "list (--set 'fluids=[..., ...]')"),
    ("domain={xmin:0.0, xmax: 2.0}", "domain.xmin:0.0", "YAML read 'xmin:0.0' as one key with "
                                     "no value: write 'xmin: 0.0' (a space after the colon)"),
    ("domain={xmn: 0.0}", "domain.xmn", "(did you mean 'domain.xmin'?)"),
    ("scenario=dam_brake", "scenario", "(did you mean 'dam_break'?)"),
])
def test_a_misspelt_key_or_a_missing_list_entry_is_named_with_a_hint(override, key, said):
    from sphlab import ConfigError, load_config

    with pytest.raises(ConfigError) as err:
        load_config(str(ROOT / "config" / "scenarios" / "balloon.yaml"), [override])
    assert err.value.path == key and said in str(err.value)


@pytest.mark.parametrize("body, said", [
    ("domain:\n  xmin:0.0\n", "domain: got 'xmin:0.0'; expected a mapping with keys ['xmax', "
     "'xmin', 'ymax', 'ymin']; YAML read 'xmin:0.0' as a string: write 'xmin: 0.0' (a space "
     "after the colon)"),
    ("domain:\n  xmn:0.0\n", "write 'xmin: 0.0' (a space after the colon)"),
    ("domain:\n  xmin:0.0\n  xmax: 2.0\n", "line 3 'xmin:0.0' has no space after its colon "
     "(write 'xmin: 0.0')"),
])
def test_a_key_with_no_space_after_its_colon_is_named_with_how_to_write_it(tmp_path, body, said):
    """YAML reads 'xmin:0.0' as one string: a section's only line becomes a string, and a
    'key: value' line after it does not parse."""
    from sphlab import ConfigError, load_config

    path = tmp_path / "c.yaml"
    path.write_text("scenario: dam_break\n" + body)
    with pytest.raises(ConfigError) as err:
        load_config(str(path), [])
    assert said in str(err.value)


@pytest.mark.parametrize("value, plain", [("0.1 m", "0.1"), ("0.1m", "0.1"), ("2 s", "2")])
def test_a_number_written_with_its_unit_is_refused_saying_how_to_write_it(value, plain):
    from sphlab import ConfigError, load_config

    with pytest.raises(ConfigError) as err:
        load_config(CONFIG, [f"time.t_end={value}"])
    assert f"(a plain number in SI units: {plain}, not {value!r}" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(CONFIG, ["time.t_end=soon"])
    assert "plain number" not in str(err.value)


@pytest.mark.parametrize("value, shown", [("-5", "-5"), ("2.5", "2.5"), ("0", "0"),
                                           ("1e30", "1e+30"), ("-3.0", "-3.0"),
                                           ("4294967296", "4294967296")])
def test_a_whole_number_out_of_range_is_asked_for_as_a_whole_number_shown_as_written(
        value, shown):
    """An integer key says "a whole number" whichever rule the value breaks (type or
    range), and shows the value as written (1e30 as 1e+30, not its 31 digits)."""
    from sphlab import ConfigError, load_config

    with pytest.raises(ConfigError) as err:
        load_config(CONFIG, [f"particles.n_particles={value}"])
    assert str(err.value) == (f"particles.n_particles: got {shown}; expected a whole number "
                              "> 0 and < 4294967296"), str(err.value)


def test_a_missing_config_file_is_named_with_the_closest_one_beside_it():
    from sphlab import ConfigError, load_config

    with pytest.raises(ConfigError) as err:
        load_config(str(ROOT / "config" / "scenarios" / "dambreak.yaml"), [])
    assert f"did you mean {str(ROOT / 'config' / 'scenarios' / 'dam_break.yaml')!r}?" in \
        str(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(str(ROOT / "config" / "scenarios" / "zzzz_qqqq.yaml"), [])
    assert "did you mean" not in str(err.value)


def test_a_config_with_a_yaml_merge_key_still_loads(tmp_path):
    """`<<: *disc` may repeat a merged key (it is an override, not a key given twice): two
    discs, the second the first moved."""
    from sphlab import load_config

    path = tmp_path / "m.yaml"
    path.write_text(Path(CONFIG).read_text() + "obstacles:\n"
                    "  - &disc {type: disc, x: 0.7, y: 0.1, r: 0.05}\n"
                    "  - {<<: *disc, x: 0.85}\n")
    cfg = load_config(str(path))
    assert [(o.x, o.y, o.r) for o in cfg.obstacles] == [(0.7, 0.1, 0.05), (0.85, 0.1, 0.05)]

"""The run record: frames streamed to a CF-1.11 netCDF4 trajectory file, written atomically.

Layout (CF "trajectory" feature type, particle dimension before time):
  dims      particle (N), time (unlimited; one entry per saved frame)
  coords    particle(particle) id, cf_role = trajectory_id
            time(time) seconds since 2000-01-01 00:00:00 (t = step dt)
            step(time) step number
  data      x, y (m), u, v (m s-1), rho (kg m-3), active on (particle, time)
            mass, rho0, fluid (flag_values / flag_meanings from the fluid names), fixed
            on (particle)
  globals   every parameter, the resolved config as YAML (``config``), provenance
            (versions, git commit, CPU, threads, date), status (``ok`` / ``unstable``),
            unstable_step, unstable_reason, CF attributes.

Storage: every variable but the time series is compressed losslessly with zlib (level
1) after the HDF5 byte shuffle (:data:`COMPRESSION`); the values read back are bit for
bit those written. The time series (one value a frame) are stored uncompressed in
fixed chunks (:data:`SERIES`), so that a record killed while it flushes stays readable.
zlib is the one filter every netCDF-4/HDF5 reader has (ParaView, VisIt, ncview,
MATLAB); zstd or blosc would need plugins there. Level 1: on the default dam break
(2,560 particles, 73 frames) levels 1-9 all give 6.3 MB (7.7 MB uncompressed), while
writing costs more with each level. The (particle, time) variables are chunked by frame,
(N, 1), so a frame is one chunk: every writer call fills a whole chunk (no partial
chunks in the cache), and readers that go frame by frame (snapshot, movie, export) read
exactly one chunk per variable. Chunks of 8 or 32 frames were no smaller (within 2 %)
and made reading one frame slower; reading one particle's trajectory touches every
chunk either way, which for these sizes (up to ~100 MB) costs well under a second.

Time: CF requires a time coordinate's units to be "<unit> since <reference>" (a bare "s"
or "seconds" fails compliance-checker's CF 1.11 checks), and xarray decodes every units
string containing "since" into datetimes. So a plain ``xr.open_dataset`` shows
2000-01-01 00:00:00 + t; :func:`open_run` (or ``decode_times=False``) keeps t in seconds.

Frames are written as they are made (memory stays bounded); the file is built under a
temporary name next to the target and renamed only when complete, so an interrupted run
never leaves a truncated file behind.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import tempfile
import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import netCDF4
import numpy as np

from sphlab.particles import RHO_LONG_NAME, VARIABLES
from sphlab.paths import temp_prefix

if TYPE_CHECKING:  # xarray is imported where it is used: writing a run needs only netCDF4
    import xarray as xr

TIME_UNITS = "seconds since 2000-01-01 00:00:00"
FRAME_VARIABLES = ("x", "y", "u", "v", "rho")
STATIC_VARIABLES = ("mass", "rho0", "fluid", "fixed")
#: netCDF4 createVariable arguments of every variable but the time series: lossless zlib
#: after the byte shuffle
COMPRESSION = {"compression": "zlib", "complevel": 1, "shuffle": True}
#: the time series (one value a frame: time, step, g_x, g_y, n_active, mass_in,
#: mass_out): uncompressed, in chunks of SERIES_CHUNK frames. A compressed chunk that is
#: still filling grows at every flush and HDF5 moves it; a kill during that flush left the
#: chunk's index pointing at space already reused, and the partial record unreadable for
#: good. An uncompressed chunk keeps its size and is rewritten in place.
SERIES_CHUNK = 512
SERIES = {"chunksizes": (SERIES_CHUNK,)}
TIME_COMMENT = ("seconds since the start of the run (the reference date is arbitrary); "
                "sphlab.open_run or xarray.open_dataset(..., decode_times=False) keep "
                "the values in seconds")
#: the CF attributes of a time coordinate in seconds (run records and per-run analyses)
TIME_ATTRS = {
    "units": TIME_UNITS, "standard_name": "time", "long_name": "simulated time",
    "calendar": "proleptic_gregorian", "axis": "T", "units_metadata": "leap_seconds: none",
    "comment": TIME_COMMENT,
}


def flag_meanings(names) -> str:
    """CF ``flag_meanings`` for the fluid ids 0, 1, ...: one word per fluid name.

    CF allows letters, digits and ``_ - . + @`` in a word: accents are dropped, other
    characters become ``_``; an empty word becomes ``fluid_<id>``; a word repeated after that gets
    ``_<id>`` appended (until it is new), so that every meaning is distinct.
    """
    words: list[str] = []
    for i, name in enumerate(names):
        ascii_name = unicodedata.normalize("NFKD", str(name).strip()).encode(
            "ascii", "ignore").decode("ascii")  # accents dropped: "héavy" -> "heavy"
        word = re.sub(r"[^A-Za-z0-9_\-.+@]", "_", ascii_name)
        if not word.strip("_"):
            word = f"fluid_{i}"
        while word in words:
            word = f"{word}_{i}"
        words.append(word)
    return " ".join(words)


def file_mode() -> int:
    """The mode an ordinary new file gets (0o666 minus the umask); mkstemp's is 0o600."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


SERIAL_LONG_NAME = "serial number of the particle in the slot (-1: empty slot)"
SERIAL_COMMENT = ("A run with sources refills the slots that particles left at an open "
                  "side: one slot (one particle coordinate) can hold several particles "
                  "over the run. Each particle has its own serial number, for the whole "
                  "run: the initial particles their slot's number, emitted particles "
                  "numbers from n_initial on, in order of emission. Follow a particle by "
                  "its serial, not by its slot.")


FRAME_ROOM_MARGIN = 2**20  # bytes left free beyond a frame (HDF5's metadata, the close)


class RunWriter:
    """Stream frames of one run into ``path`` (atomically, on :meth:`close`).

    Use as a context manager: an exception inside the block deletes the partial file.

    The fluid names for ``fluid``'s ``flag_meanings`` come from ``attrs["fluid_names"]``
    (comma-separated, as config validation guarantees no commas in a name); without
    that attribute the fluids are named ``fluid_0``, ``fluid_1``, ...
    """

    def __init__(self, path: str | os.PathLike, particles, attrs: dict[str, Any],
                 partial: str | os.PathLike | None = None, serial: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if partial is None:  # a fresh temporary name next to the target
            fd, tmp = tempfile.mkstemp(prefix=temp_prefix(self.path), suffix=".tmp",
                                       dir=self.path.parent)
            os.close(fd)
        else:  # a known name, so that a checkpoint can find the frames again
            tmp = str(partial)
            open(tmp, "wb").close()
        os.chmod(tmp, file_mode())
        self.tmp = Path(tmp)
        self.ds = None
        try:
            self._create(particles, attrs, serial)
        except BaseException:
            self.abort()
            raise

    @classmethod
    def reopen(cls, path: str | os.PathLike, partial: str | os.PathLike,
               n_frames: int) -> RunWriter:
        """Continue the record in ``partial`` (frames from index ``n_frames`` on are
        overwritten), to be moved to ``path`` on :meth:`close`."""
        self = cls.__new__(cls)
        self.path, self.tmp = Path(path), Path(partial)
        self.ds = netCDF4.Dataset(self.tmp, "a")
        try:
            if self.ds.dimensions["time"].size < n_frames:
                raise ValueError(f"{partial} holds {self.ds.dimensions['time'].size} frames; "
                                 f"the checkpoint expects at least {n_frames}")
            self._bind()
        except BaseException:
            self.ds.close()
            raise
        self.n_frames = n_frames
        return self

    def sync(self) -> None:
        """Flush what has been written to disk (before a checkpoint refers to it)."""
        self.ds.sync()

    def suspend(self) -> Path:
        """Close the partial record and keep it (for a resume); returns its path."""
        self.ds.close()
        self.ds = None
        return self.tmp

    @property
    def has_serial(self) -> bool:
        """Whether the record numbers its particles (``serial``: a run with sources)."""
        return self._serial is not None

    def _bind(self) -> None:
        ds = self.ds
        self._serial = ds["serial"] if "serial" in ds.variables else None
        self._t, self._step = ds["time"], ds["step"]
        self._g = (ds["g_x"], ds["g_y"])
        self._series = {name: ds[name] for name in ("n_active", "mass_in", "mass_out")}
        self._active = ds["active"]
        self._frame_vars = {name: ds[name] for name in FRAME_VARIABLES}
        # the frames are written as given (plain arrays: NaN is the declared fill value,
        # nothing is scaled), without netCDF4's masking and scaling checks and by slices
        # (write_frame): those checks were most of a small write's time (docs/performance.md)
        serial = [self._serial] if self._serial is not None else []
        for var in (self._t, self._step, *self._g, *self._series.values(), self._active,
                    *self._frame_vars.values(), *serial):
            var.set_auto_maskandscale(False)

    def write_end_state(self, bin_position: np.ndarray, restart_state: str) -> None:
        """The end state of a finished run (see :mod:`sphlab.checkpoint`)."""
        if "bin_position" not in self.ds.variables:
            var = self.ds.createVariable("bin_position", "i8", ("particle",),
                                         fill_value=False, **COMPRESSION)
            var.setncatts({"units": "1", "long_name": "position of the particle in the "
                           "kernels' summation order after the last step (for sphlab run "
                           "--extend)"})
        self.ds["bin_position"][:] = bin_position
        self.ds.setncatts({"restart_state": restart_state})

    def _create(self, particles, attrs, serial: bool) -> None:
        n = len(particles)
        self.ds = ds = netCDF4.Dataset(self.tmp, "w", format="NETCDF4")
        ds.setncatts(_clean_attrs(attrs))
        ds.createDimension("particle", n)
        ds.createDimension("time", None)
        pid = ds.createVariable("particle", "i4", ("particle",), **COMPRESSION)
        pid.setncatts({"long_name": "particle id", "cf_role": "trajectory_id"})
        pid[:] = np.arange(n, dtype=np.int32)
        t = ds.createVariable("time", "f8", ("time",), **SERIES)
        t.setncatts(TIME_ATTRS)
        st = ds.createVariable("step", "i8", ("time",), **SERIES)
        st.setncatts({"long_name": "time step number", "units": "1"})
        gxv = ds.createVariable("g_x", "f8", ("time",), fill_value=False, **SERIES)
        gxv.setncatts({"units": "m s-2", "long_name": "external acceleration along x at t"})
        gyv = ds.createVariable("g_y", "f8", ("time",), fill_value=False, **SERIES)
        gyv.setncatts({"units": "m s-2", "long_name": "external acceleration along y at t"})
        self._g = (gxv, gyv)
        self._series = {}
        for name, dtype, units, long_name in (
                ("n_active", "i8", "1", "number of particles (active slots)"),
                ("mass_in", "f8", "kg m-1", "mass emitted by sources since t = 0"),
                ("mass_out", "f8", "kg m-1", "mass removed at open boundaries since t = 0")):
            var = ds.createVariable(name, dtype, ("time",), fill_value=False, **SERIES)
            var.setncatts({"units": units, "long_name": long_name})
            self._series[name] = var
        chunk = (max(1, n), 1)
        # auxiliary time series are listed as coordinates: CF then reads them as data of
        # the trajectory record rather than as separate time series features; the data
        # of the particles also name the positions x, y, their spatial coordinates
        self._coords = "time step g_x g_y n_active mass_in mass_out particle"
        data_coords = f"{self._coords} x y"
        act = ds.createVariable("active", "i1", ("particle", "time"), chunksizes=chunk,
                                fill_value=False, **COMPRESSION)
        act.setncatts({"units": "1", "long_name": "1 if the slot holds a particle, else 0 "
                       "(x, y, u, v, rho are NaN then)", "coordinates": data_coords,
                       "flag_values": np.array([0, 1], dtype="i1"),
                       "flag_meanings": "empty_slot particle"})
        self._active = act
        if serial:
            var = ds.createVariable("serial", "i8", ("particle", "time"), chunksizes=chunk,
                                    fill_value=False, **COMPRESSION)
            var.setncatts({"units": "1", "long_name": SERIAL_LONG_NAME,
                           "comment": SERIAL_COMMENT, "coordinates": data_coords})
        self._frame_vars = {}
        for name in FRAME_VARIABLES:
            dtype, units, long_name, std = VARIABLES[name]
            # an empty slot's x, y, u, v, rho are NaN: declared as the fill value, so that
            # every CF reader (not only xarray) takes them for missing data
            var = ds.createVariable(name, dtype, ("particle", "time"), chunksizes=chunk,
                                    fill_value=np.nan if dtype.startswith("f") else False,
                                    **COMPRESSION)
            if name == "rho":
                long_name = RHO_LONG_NAME.get(str(attrs.get("density_formulation", "seed")),
                                              long_name)
            meta = {"units": units, "long_name": long_name,
                    "coordinates": self._coords if name in ("x", "y") else data_coords}
            if std:
                meta["standard_name"] = std
            var.setncatts(meta)
            self._frame_vars[name] = var
        for name in STATIC_VARIABLES:
            dtype, units, long_name, _ = VARIABLES[name]
            var = ds.createVariable(name, dtype, ("particle",), fill_value=False,
                                    **COMPRESSION)
            var.setncatts({"units": units, "long_name": long_name})
            if name == "fixed":
                var.setncatts({"flag_values": np.array([0, 1], dtype=dtype),
                               "flag_meanings": "moving fixed"})
            if name == "fluid":
                names = [f for f in str(attrs.get("fluid_names", "")).split(",") if f]
                n_fluids = max(len(names), int(particles.fluid.max(initial=-1)) + 1, 1)
                names += [f"fluid_{i}" for i in range(len(names), n_fluids)]
                var.setncatts({"flag_values": np.arange(n_fluids, dtype=dtype),
                               "flag_meanings": flag_meanings(names)})
            var[:] = getattr(particles, name).astype(dtype)
        self._bind()
        self.n_frames = 0

    def write_frame(self, step: int, t: float, particles, g=(np.nan, np.nan),
                    flux=(0.0, 0.0), serial: np.ndarray | None = None) -> None:
        """Append frame ``step`` at time t. ``serial`` (by slot) is required exactly when
        the record has the variable; an empty slot is written as -1."""
        if (serial is None) != (self._serial is None):
            raise ValueError("write_frame: serial numbers given to a record without them, "
                             "or missing for one with them")
        self._check_room(len(particles.x))
        i = self.n_frames
        frame = slice(i, i + 1)
        active = particles.active
        for var, value in ((self._t, t), (self._step, step), (self._g[0], g[0]),
                           (self._g[1], g[1]),
                           (self._series["n_active"], np.count_nonzero(active)),
                           (self._series["mass_in"], flux[0]),
                           (self._series["mass_out"], flux[1])):
            var[frame] = np.array([value], dtype=var.dtype)
        self._active[:, frame] = np.asarray(active)[:, None]
        for name, var in self._frame_vars.items():
            var[:, frame] = np.asarray(getattr(particles, name))[:, None]
        if serial is not None:
            self._serial[:, frame] = np.where(active != 0, serial, -1)[:, None]
        self.n_frames += 1

    def _check_room(self, n: int) -> None:
        """OSError (ENOSPC) before a frame when the disk the record is written on has less
        free than the frame takes uncompressed plus FRAME_ROOM_MARGIN: a disk that another
        program filled is found at that frame (HDF5 keeps frames in its cache, so the
        write itself would fail only when the record is closed, after the whole run; and
        a partial record whose writes failed inside HDF5 may not read back for --resume).
        File systems of no size (and unreadable ones) are not checked."""
        try:
            usage = shutil.disk_usage(self.tmp.parent)
        except OSError:
            return
        per_particle = sum(v.dtype.itemsize for v in self._frame_vars.values()) + 9
        need = n * per_particle + FRAME_ROOM_MARGIN
        if usage.total > 0 and usage.free < need:
            raise OSError(errno.ENOSPC, f"No space left on device: {usage.free} bytes free "
                          f"where a frame needs about {need}", str(self.path))

    def set_attrs(self, attrs: dict[str, Any]) -> None:
        self.ds.setncatts(_clean_attrs(attrs))

    def close(self) -> Path:
        """Finish the file, flush it to disk and move it into place."""
        self.ds.close()
        with open(self.tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(self.tmp, self.path)
        return self.path

    def release(self) -> None:
        """Close the partial record as far as it can be and keep it (after an error, for
        a resume from an earlier checkpoint: its first frames are what that counts)."""
        try:
            if self.ds is not None:
                self.ds.close()
        except Exception:  # noqa: BLE001 - the error that ended the run is reported
            pass
        self.ds = None

    def abort(self) -> None:
        try:
            if self.ds is not None:
                self.ds.close()
        except Exception:  # noqa: BLE001 - the file is being discarded anyway
            pass
        self.ds = None
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()


def _clean_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """netCDF attributes must be str, numbers or 1-D numeric arrays (no None, no bool)."""
    out = {}
    for key, value in attrs.items():
        if value is None:
            value = "none"
        elif isinstance(value, bool | np.bool_):
            value = int(value)
        elif isinstance(value, list | tuple):
            value = np.asarray(value, dtype=np.float64)
        out[key] = value
    return out


def write_atomically(path: str | os.PathLike, write: Callable[[Path], None],
                     suffix: str = ".tmp") -> Path:
    """Create ``path`` atomically: ``write(tmp)`` writes a temporary file (name ending in
    ``suffix``) next to it, which is then renamed to ``path``; if ``write`` fails, nothing
    is left behind. Parent directories are made; the file gets the ordinary mode."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path, 12 + len(suffix)), suffix=suffix,
                               dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        os.chmod(tmp, file_mode())
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def make_dirs(path: str | os.PathLike) -> list[Path]:
    """Make directory ``path`` and its missing parents; return the ones made, deepest
    first, for :func:`remove_made_dirs` should the command then fail."""
    path = Path(path)
    made = []
    probe = path
    while not os.path.lexists(probe) and probe != probe.parent:
        made.append(probe)
        probe = probe.parent
    path.mkdir(parents=True, exist_ok=True)
    return made


def remove_made_dirs(made: list[Path]) -> None:
    """Remove the directories :func:`make_dirs` made, deepest first, each only while it is
    empty (a directory that existed before, or holds anyone's file, is kept)."""
    for folder in made:
        try:
            folder.rmdir()
        except OSError:
            break


def write_dataset(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write an analysis Dataset to netCDF atomically (no fill value on coordinates)."""
    encoding = {name: {"_FillValue": None} for name in ds.coords}
    return write_atomically(path, lambda tmp: ds.to_netcdf(tmp, encoding=encoding,
                                                           format="NETCDF4"))


def write_csv(table, path: str | os.PathLike) -> Path:
    """Write a pandas DataFrame to CSV atomically."""
    return write_atomically(path, lambda tmp: table.to_csv(tmp, index=False))


def open_run(path: str | os.PathLike, *, decode_times: bool = False) -> xr.Dataset:
    """Open a run record with xarray; time stays in seconds since the epoch by default."""
    import xarray as xr

    return xr.open_dataset(path, decode_times=decode_times)


class RecordError(ValueError):
    """A file that a command cannot read as a sphlab run record; the message says why,
    naming the variable or attribute, what it holds and what was expected."""


#: (dimensions in order, dtype kinds, expected in words) of the variables that readers use
RECORD_LAYOUT: dict[str, tuple[tuple[str, ...], str, str]] = {
    "time": (("time",), "iuf", "a float or integer type (s)"),
    "step": (("time",), "iu", "an integer type"),
    "x": (("particle", "time"), "iuf", "a float or integer type (m)"),
    "y": (("particle", "time"), "iuf", "a float or integer type (m)"),
    "u": (("particle", "time"), "iuf", "a float or integer type (m s-1)"),
    "v": (("particle", "time"), "iuf", "a float or integer type (m s-1)"),
    "rho": (("particle", "time"), "iuf", "a float or integer type (kg m-3)"),
    "active": (("particle", "time"), "iu", "an integer type (0/1)"),
    "serial": (("particle", "time"), "iu", "an integer type (particle serial numbers)"),
    "particle": (("particle",), "iu", "an integer type (ids)"),
    "mass": (("particle",), "iuf", "a float or integer type (kg m-1)"),
    "rho0": (("particle",), "iuf", "a float or integer type (kg m-3)"),
    "fluid": (("particle",), "iu", "an integer type (fluid ids)"),
    "fixed": (("particle",), "iu", "an integer type (0/1)"),
}
#: the variables each reading command needs (present, of the layout above)
RECORD_VARIABLES = {
    "info": ("x", "y", "u", "v", "rho", "fluid", "time", "rho0"),
    "snapshot": ("x", "y", "u", "v", "rho", "fluid", "time"),
    "export": ("x", "y", "u", "v", "rho", "time"),
}
#: global attributes that info and snapshot read: one finite number each
RECORD_NUMBERS = ("dt", "h", "spacing", "n_steps", "save_every", "kappa", "mu", "beta")


def _shown(value, limit: int = 120) -> str:
    """``value`` for a message: its repr (arrays as lists), cut to ``limit`` characters."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def dtype_kind(var) -> str:
    """The numpy kind of a netCDF4 variable's type ('U' for variable-length strings, '?'
    for a type numpy has no kind for: vlen or enum types)."""
    if var.dtype is str:
        return "U"
    try:
        return np.dtype(var.dtype).kind
    except TypeError:
        return "?"


def _type_name(var) -> str:
    return "str" if var.dtype is str else str(getattr(var.dtype, "name", var.dtype))


def check_variable(ds: netCDF4.Dataset, name: str, dims: tuple[str, ...], kinds: str,
                   expected: str) -> None:
    """RecordError unless variable ``name`` of ``ds`` has dimensions ``dims`` (in that
    order) and a dtype of one of ``kinds``."""
    var = ds.variables[name]
    if tuple(var.dimensions) != dims:
        raise RecordError(f"its variable {name!r} has the dimensions {tuple(var.dimensions)}; "
                          f"expected {dims}")
    if dtype_kind(var) not in kinds:
        raise RecordError(f"its variable {name!r} is of type {_type_name(var)}; expected "
                          f"{expected}")


def _numbers(attrs: dict, key: str, size: int, what: str) -> np.ndarray:
    """Global attribute ``key`` as ``size`` finite numbers, else RecordError naming it."""
    if key not in attrs:
        raise RecordError(f"it lacks the attribute {key!r}; expected {what}")
    value = np.atleast_1d(attrs[key])
    if value.dtype.kind not in "iuf" or value.size != size or not np.isfinite(value).all():
        raise RecordError(f"its attribute {key!r} is {_shown(attrs[key])}; expected {what}")
    return value.astype(np.float64)


def _obstacles_problem(text) -> str:
    """Why the ``obstacles`` attribute cannot be drawn ('' if it can)."""
    import json

    try:
        obstacles = json.loads(text or "[]") if isinstance(text, str) else None
    except ValueError:
        obstacles = None
    if not isinstance(obstacles, list):
        return "a JSON list of obstacles"
    need = {"disc": ("x", "y", "r"), "rectangle": ("xmin", "xmax", "ymin", "ymax")}
    for ob in obstacles:
        if not isinstance(ob, dict) or ob.get("type") not in ("disc", "rectangle", "polygon"):
            return "obstacles of type 'disc', 'rectangle' or 'polygon'"
        if ob["type"] == "polygon":
            try:
                points = np.asarray(ob.get("points"), dtype=np.float64)
            except (TypeError, ValueError):
                points = np.empty(0)
            if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
                return "polygon obstacles with at least three [x, y] points"
        elif not all(isinstance(ob.get(k), int | float) and not isinstance(ob.get(k), bool)
                     for k in need[ob["type"]]):
            return f"{ob['type']} obstacles with the numbers {list(need[ob['type']])}"
    return ""


def check_record(ds: netCDF4.Dataset, command: str) -> None:
    """RecordError unless ``ds`` is a run record that ``command`` (``info``, ``snapshot``
    or ``export``) can read: the particle and time dimensions, the variables it reads
    with their dimensions (names and order) and dtypes, and the global attributes it
    reads. Export's other per-particle variables are checked by :mod:`sphlab.export`."""
    for dim in ("particle", "time"):
        if dim not in ds.dimensions:
            raise RecordError(f"it has no dimension {dim!r}; expected the dimensions "
                              "('particle', 'time')")
    need = RECORD_VARIABLES[command]
    missing = [v for v in need if v not in ds.variables]
    if missing:
        raise RecordError(f"it lacks the variables {missing}")
    for name in need + tuple(v for v in ("step",) if command == "export"):
        if name in ds.variables:
            check_variable(ds, name, *RECORD_LAYOUT[name])
    if command == "export":
        return
    attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
    for key in RECORD_NUMBERS:
        _numbers(attrs, key, 1, "a finite number")
    xmin, xmax, ymin, ymax = _numbers(attrs, "domain", 4,
                                      "four finite numbers [xmin, xmax, ymin, ymax] (m)")
    if not (xmin < xmax and ymin < ymax):
        raise RecordError(f"its attribute 'domain' is {_shown(attrs['domain'])}; expected "
                          "[xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax (m)")
    if command == "info":
        _numbers(attrs, "g", 2, "two finite numbers [g_x, g_y] (m s-2)")
    if command == "snapshot":  # also what sphlab movie reads
        check_frame_times(ds, " (the panels and frames are picked by them)")
        if attrs.get("boundary") == "circle" and "circle_r_max" in attrs:
            r = _numbers(attrs, "circle_r_max", 1, "a finite number > 0 (m)")
            if not r[0] > 0:
                raise RecordError(f"its attribute 'circle_r_max' is {_shown(r[0])}; "
                                  "expected a finite number > 0 (m)")
        if "obstacles" in attrs:
            problem = _obstacles_problem(attrs["obstacles"])
            if problem:
                raise RecordError(f"its attribute 'obstacles' is {_shown(attrs['obstacles'])}"
                                  f"; expected {problem}")


def check_frame_times(ds: netCDF4.Dataset, why: str = "") -> None:
    """RecordError unless every saved frame has a time (not the fill value), finite and
    increasing; ``why``: what the command needs them for, said after 'finite times'."""
    if "time" not in ds.variables or not ds.dimensions["time"].size:
        return
    var = ds["time"]
    t = np.asarray(var[:], dtype=np.float64)  # the record is read unmasked
    fill = getattr(var, "_FillValue", netCDF4.default_fillvals["f8"])
    unwritten = np.flatnonzero(t == fill)
    if unwritten.size:
        raise RecordError(f"time: frame {int(unwritten[0])} holds the fill value "
                          f"{float(fill)!r} (never written); expected the time of every frame")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise RecordError(f"time: got {float(t[bad[0]])!r} at frame {int(bad[0])}; expected "
                          f"finite times{why}")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0])
        raise RecordError(f"time: got {float(t[k + 1])!r} at frame {k + 1} after "
                          f"{float(t[k])!r}; expected increasing times")


def open_record(path: str | os.PathLike) -> netCDF4.Dataset:
    """``path`` opened with netCDF4 (read only, no masking), or RecordError saying why it
    cannot be: empty, not netCDF, unreadable."""
    try:
        if os.path.getsize(path) == 0:
            raise RecordError("it is an empty file (0 bytes)")
        ds = netCDF4.Dataset(path, "r")
    except OSError as exc:
        raise RecordError(f"it is not a readable netCDF file ({exc.strerror or exc})") from None
    ds.set_auto_mask(False)
    return ds


def record_problem(path: str | os.PathLike, command: str) -> str:
    """Why ``path`` is not a run record that ``command`` can read ('' if it is one)."""
    try:
        with open_record(path) as ds:
            check_record(ds, command)
    except RecordError as exc:
        return str(exc)
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
        return f"it cannot be read ({str(exc) or type(exc).__name__})"
    return ""


def summarize(path: str | os.PathLike) -> str:
    """A human-readable summary of a run record (used by ``sphlab info``).

    Read with netCDF4 directly (not xarray), so that ``sphlab info`` starts fast; only
    the attributes, the time axis and the last frame's densities are read.
    """
    with netCDF4.Dataset(path, "r") as ds:
        ds.set_auto_mask(False)
        a = {k: ds.getncattr(k) for k in ds.ncattrs()}
        t = ds["time"][:]
        n_frames = ds.dimensions["time"].size
        lines = [
            f"{path}",
            f"  scenario      {a.get('scenario')}  ({a.get('title', '')})",
            f"  status        {a.get('status')}"
            + ("" if a.get("status") == "ok"
               else f" (a partial record: {n_frames} frames saved so far)"
               if a.get("status") == "running"
               else f" at step {a.get('unstable_step')}: {a.get('unstable_reason')}"),
            f"  particles     {_particle_counts(ds)}  fluids {a.get('fluid_names')}",
            f"  density       {a.get('density_formulation', 'seed')}, rest densities "
            f"{[float(v) for v in np.atleast_1d(a.get('fluid_rho0', []))]} kg m-3",
            f"  frames        {n_frames}  t = {t[0]:.4g} .. {t[-1]:.4g} s"
            if t.size else "  frames        0",
            f"  steps         {a.get('n_steps')} x dt = {a.get('dt'):.4g} s,"
            f" save_every {a.get('save_every')}",
            f"  h             {a.get('h'):.4g} m (spacing {a.get('spacing'):.4g} m)",
            f"  kappa, mu     {a.get('kappa')}, {a.get('mu')}   beta {a.get('beta')}",
            f"  gravity       {[float(v) for v in np.atleast_1d(a.get('g'))]} m s-2"
            + _forcing_text(ds),
            f"  boundary      {_boundary_text(a)}",
            f"  obstacles     {_obstacles_text(a.get('obstacles'))}",
            *_sources_lines(ds, a),
            f"  domain        {[float(v) for v in np.atleast_1d(a.get('domain'))]} m"
            + (" (the hashing box)" if a.get("boundary") == "circle" else ""),
            f"  mass rule     {a.get('mass_rule')}",
            f"  sphlab        {a.get('sphlab_version')}"
            + (f" (commit {a['git_commit']})" if a.get("git_commit", "none") != "none"
               else ""),
        ]
        if n_frames:
            rho = ds["rho"][:, n_frames - 1] / ds["rho0"][:]
            fixed = (ds["fixed"][:] != 0 if "fixed" in ds.variables  # an obstacle's particles
                     else np.zeros(rho.shape, bool))
            # inactive slots (sources, open sides) are NaN
            rho = rho[np.isfinite(rho) & ~fixed]
            if rho.size:
                lines.append(f"  last frame    rho/rho0 in [{rho.min():.4g}, {rho.max():.4g}]"
                             + (" (moving particles)" if fixed.any() else ""))
    return "\n".join(lines)


def _boundary_text(a: dict) -> str:
    """The record's boundary: the box's walls (and its open sides), or the circle with
    its radius (from the record's ``config``)."""
    kind = a.get("boundary", "walls")
    if kind == "circle":
        import yaml

        try:
            r = float(yaml.safe_load(a.get("config", ""))["circle"]["r_max"])
            return f"circle of radius {r:g} m centred at (0, 0), beta {a.get('beta')}"
        except (yaml.YAMLError, KeyError, TypeError, ValueError):
            return "circle"
    sides = str(a.get("open_sides", "none"))
    return f"{kind}" + ("" if sides == "none" else f", open sides: {sides}")


def _sources_lines(ds: netCDF4.Dataset, a: dict) -> list[str]:
    """What a record's sources emitted, and its fixed particles, where it has them."""
    lines = []
    if "serial" in ds.variables:  # a run with sources numbers its particles
        lines.append(f"  sources       {a['source_emitted']} particles emitted, "
                     f"{a.get('source_skipped', 0)} skipped (no free slot), "
                     f"{a.get('n_capacity', ds.dimensions['particle'].size)} slots")
    if "fixed" in ds.variables:
        n_fixed = int(np.count_nonzero(np.asarray(ds["fixed"][:])))
        if n_fixed:
            lines.append(f"  fixed         {n_fixed} particles (boundary particles of "
                         "obstacles)")
    return lines


def _forcing_text(ds: netCDF4.Dataset) -> str:
    """What the frames' g(t) spans when the forcing changes it (shaking, a switch)."""
    if "g_x" not in ds.variables or "g_y" not in ds.variables:
        return ""
    gx, gy = np.asarray(ds["g_x"][:], dtype=float), np.asarray(ds["g_y"][:], dtype=float)
    if gx.size == 0 or (np.ptp(gx) == 0 and np.ptp(gy) == 0):
        return ""
    return (f"; time-dependent: g_x {gx.min():.4g} .. {gx.max():.4g}, g_y {gy.min():.4g} "
            f".. {gy.max():.4g} m s-2 over the frames")


def _obstacles_text(text) -> str:
    """The obstacles of a record's ``obstacles`` attribute (JSON), by type."""
    try:
        obs = json.loads(text) if isinstance(text, str) else []
    except ValueError:
        return "(unreadable)"
    if not isinstance(obs, list) or not obs:
        return "none"
    kinds = [str(o.get("type", "?")) if isinstance(o, dict) else "?" for o in obs]
    return f"{len(obs)}: {', '.join(kinds)}"


def _particle_counts(ds: netCDF4.Dataset) -> str:
    """The particle count of a record; for a run whose sources and open sides change it,
    the count at the first frame, the range over the frames and the slots."""
    slots = ds.dimensions["particle"].size
    n_active = ds["n_active"][:] if "n_active" in ds.variables else np.zeros(0)
    if n_active.size == 0 or (n_active.min() == n_active.max() == slots):
        return str(slots)
    return (f"{int(n_active[0])} in the first frame, {int(n_active.min())} .. "
            f"{int(n_active.max())} over the frames, in {slots} slots")


def read_experiment(path: str | os.PathLike):
    """A table of experimental data (CSV with ``#`` comment lines, e.g. the Martin & Moyce
    tables of data/) as a pandas DataFrame."""
    import pandas as pd

    return pd.read_csv(path, comment="#")

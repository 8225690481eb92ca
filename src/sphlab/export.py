"""Export a run record to VTK for ParaView and VisIt: one ``.vtu`` per frame + a ``.pvd``.

``export_vtk("run.nc", "out/")`` writes ``out/run_0000.vtu``, ``out/run_0001.vtu``, ...
(one VTK XML unstructured grid per saved frame, a vertex cell per particle) and
``out/run.pvd``, the time series that ParaView and VisIt open as one dataset with the
frames' times (s).

What each ``.vtu`` holds, taken from the record without conversion:

- points: (x, y, 0) in m, one per particle slot of the record (so point i is slot i in
  every frame: particle i in a run without sources, as ParaView's temporal filters
  expect; a run with sources refills slots, and its ``serial`` point data tells the
  particles apart);
- point data ``velocity``: (u, v, 0) in m s-1, a 3-component vector;
- point data for every other (particle, time) variable of the record: ``rho``
  (kg m-3), in a run with sources ``serial`` (the particle's own number, -1 in an empty
  slot) and, where present, ``active`` (1 while the slot holds a particle; empty
  slots of source/open-boundary runs have NaN positions and fields, as in the record:
  a Threshold on ``active`` between 1 and 1 shows only the particles);
- point data for every (particle) variable: ``particle`` (id), ``mass`` (kg m-1),
  ``rho0`` (kg m-3), ``fluid`` (id) and ``fixed`` (0/1);
- field data ``TimeValue`` (s) and ``step``.

Library: meshio (MIT; pure Python + numpy) rather than pyevtk, because meshio also
*reads* VTU, so the tests read every file back with the same library and compare each
value with the netCDF record; pyevtk only writes. meshio has no ``.pvd`` writer, and a
``.pvd`` is a short XML list of (time, file) pairs, so it is written here with the
standard library's ElementTree. Values are stored in binary (base64, zlib-compressed
blocks, VTK's own format), in the record's dtypes: nothing is rounded.

Input: the record's dimensions, the dimensions (in order) and dtypes of every variable
exported are checked first (:func:`sphlab.io.check_record`); a bad record is refused.

Output: the directory is made if missing (and removed again, with the parents made, if
the export fails or is interrupted); an empty path, an existing path that is not a
directory, and a file to be written that is the input record (through any link) or not a
regular file are refused (:class:`ExportError`) before anything is written. Every file
is first written into a hidden temporary directory inside the output directory and moved
into place only when complete, the ``.pvd`` last, so an interrupted export leaves no
half-written file (at most some complete ``.vtu`` files of the new export beside an
older ``.pvd``). Frame files of an
earlier export of the same name that the new one does not have are removed.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import netCDF4
import numpy as np

from sphlab.io import (
    RECORD_LAYOUT,
    RECORD_VARIABLES,
    RecordError,
    check_frame_times,
    check_record,
    check_variable,
    file_mode,
    make_dirs,
    open_record,
    remove_made_dirs,
)
from sphlab.paths import NAME_MAX, temp_prefix

REQUIRED = RECORD_VARIABLES["export"]


#: record variables that describe the run's bookkeeping, not the particles
_NOT_EXPORTED = ("bin_position",)


class ExportError(Exception):
    """An export that cannot be done; ``usage`` is True when the arguments are at fault
    (an output path that is not a directory), False for a bad input file."""

    def __init__(self, message: str, *, usage: bool = False):
        super().__init__(message)
        self.usage = usage


def default_name(record: Path) -> str:
    """The series' name of a record: its file name without ``.nc`` (an unfinished run's
    ``run.nc.partial`` too: ``run``)."""
    name = record.name
    for suffix in (".partial", ".nc"):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
    return name if name != record.name else record.stem


def frame_name(stem: str, index: int, n_frames: int) -> str:
    """File name of frame ``index``: ``<stem>_0000.vtu`` (at least 4 digits)."""
    width = max(4, len(str(max(n_frames - 1, 0))))
    return f"{stem}_{index:0{width}d}.vtu"


def _frame_mesh(ds: netCDF4.Dataset, i: int, static: dict[str, np.ndarray],
                frame_vars: list[str], cells):
    import meshio

    x = ds["x"][:, i]
    points = np.column_stack([x, ds["y"][:, i], np.zeros_like(x)])
    u = ds["u"][:, i]
    point_data = {"velocity": np.column_stack([u, ds["v"][:, i], np.zeros_like(u)])}
    for name in frame_vars:
        point_data[name] = np.ascontiguousarray(ds[name][:, i])
    point_data.update(static)
    return meshio.Mesh(points, cells, point_data=point_data)


def _add_field_data(path: Path, t: float, step: int | None) -> None:
    """Insert VTK XML field data (``TimeValue``, the frame's time in s, which VTK >= 8.2
    readers take as the dataset's time, and ``step``) into a meshio-written ``.vtu``:
    meshio 5.3 reads FieldData but does not write it. ``repr`` gives the float exactly."""
    arrays = [f'<DataArray type="Float64" Name="TimeValue" NumberOfTuples="1" '
              f'format="ascii">{float(t)!r}</DataArray>']
    if step is not None:
        arrays.append(f'<DataArray type="Int64" Name="step" NumberOfTuples="1" '
                      f'format="ascii">{int(step)}</DataArray>')
    block = "\n<FieldData>\n" + "\n".join(arrays) + "\n</FieldData>"
    data = path.read_bytes()
    tag = b"<UnstructuredGrid>"
    at = data.find(tag)
    if at < 0:  # meshio's layout changed: refuse rather than write a file without time
        raise RuntimeError(f"{path}: no <UnstructuredGrid> element to add FieldData to")
    at += len(tag)
    path.write_bytes(data[:at] + block.encode("ascii") + data[at:])


def _write_pvd(path: Path, entries: list[tuple[float, str]]) -> None:
    root = ET.Element("VTKFile", type="Collection", version="0.1",
                      byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="0", file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def _targets_problem(run: Path, out_dir: Path, names: list[str]) -> str:
    """Why export must not write the files ``names`` into ``out_dir`` ('' if it may): one
    of them exists and is not a regular file, or is the record being exported (the same
    file through any link), or a name is longer than the file system allows."""
    too_long = [n for n in names if len(os.fsencode(n)) > NAME_MAX]
    if too_long:
        return (f"the record's name makes the file name {too_long[0]!r} "
                f"({len(os.fsencode(too_long[0]))} bytes); expected at most {NAME_MAX} "
                "(rename the record)")
    if not out_dir.is_dir():
        return ""
    src = os.stat(run)
    for name in names:
        target = out_dir / name
        try:
            st = os.stat(target)
        except FileNotFoundError:
            continue
        except OSError as exc:
            return f"cannot use {str(target)!r} ({exc.strerror})"
        if (st.st_dev, st.st_ino) == (src.st_dev, src.st_ino):
            return (f"{str(target)!r} is the input record {str(run)!r}, which export would "
                    "overwrite; expected an output directory without it (or rename the "
                    "record)")
        if not stat.S_ISREG(st.st_mode):
            return (f"{str(target)!r} exists and is not a regular file; expected a file "
                    "export may replace (it is left untouched)")
    return ""


def _out_dir_problem(out_dir: str) -> str:
    """Why ``out_dir`` cannot be the output directory ('' if it can, made if missing)."""
    if not out_dir.strip():
        return "--output: got an empty path; expected a directory path"
    path = Path(out_dir)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        return f"--output: cannot use {out_dir!r} ({exc.strerror})"
    if st is not None and not stat.S_ISDIR(st.st_mode):
        return f"--output {out_dir!r} exists and is not a directory"
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return f"--output {out_dir!r}: {str(probe)!r} is not a directory"
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        return (f"--output {out_dir!r}: cannot write in {str(probe)!r} (permission denied "
                "or a read-only file system)")
    return ""


def _check_exported(ds: netCDF4.Dataset) -> None:
    """RecordError unless every per-particle variable that export copies is numeric and
    on (particle) or (particle, time), the layout :data:`sphlab.io.RECORD_LAYOUT` gives."""
    for name, var in ds.variables.items():
        dims = tuple(var.dimensions)
        if "particle" not in dims or name in _NOT_EXPORTED:
            continue
        if name in RECORD_LAYOUT:
            check_variable(ds, name, *RECORD_LAYOUT[name])
        elif "time" in dims:  # a frame variable: (particle, time), as the record writes
            check_variable(ds, name, ("particle", "time"), "iuf", "a float or integer type")
        elif dims == ("particle",):
            check_variable(ds, name, dims, "iuf", "a float or integer type")
        # other layouts, e.g. (particle, k), are not exported
    check_frame_times(ds, " (the .pvd orders the frames by them)")


def _check_stop(stop) -> None:
    if stop is not None and stop():
        from sphlab.signals import Interrupted

        raise Interrupted(stop.signum)


def export_vtk(run: str | os.PathLike, out_dir: str | os.PathLike, stop=None,
               name: str | None = None) -> Path:
    """Write the frames of run record ``run`` as ``.vtu`` files and a ``.pvd`` series
    into ``out_dir`` (see the module docstring), named after ``name`` (default: the
    record's file name without its suffix); return the ``.pvd`` path. Frames of an
    earlier export of that name that this one does not have are removed.

    Raises :class:`ExportError` for an output path that is empty or exists and is not a
    directory, or a file export would write that is the record itself or not a regular
    file (``usage=True``; nothing is written), or an input that is not a sphlab run
    record (its dimensions, variables and dtypes are checked before anything is
    written). A directory that export makes is removed again if the export then fails
    or is interrupted; one that existed is never removed. ``stop`` (a
    :class:`sphlab.signals.StopFlag`) is asked before each frame and before the files are
    put in place: a signal whose exception a library swallowed still stops the export
    (raising :class:`sphlab.signals.Interrupted`), with nothing written.
    """
    import meshio

    problem = _out_dir_problem(os.fspath(out_dir))
    if problem:
        raise ExportError(problem, usage=True)
    if name is not None and (not name or name in (".", "..") or "/" in name
                             or "\0" in name or name.startswith(".")):
        raise ExportError(f"--name: got {name!r}; expected a file name of its own (no '/', "
                          "not empty, not starting with '.')", usage=True)
    run, out_dir = Path(run), Path(out_dir)
    try:
        ds = open_record(run)
    except RecordError as exc:
        raise ExportError(f"{str(run)!r} is not a sphlab run record ({exc})") from None
    with ds:
        try:
            check_record(ds, "export")
            _check_exported(ds)
        except RecordError as exc:
            raise ExportError(f"{str(run)!r} is not a sphlab run record ({exc})") from None
        n = ds.dimensions["particle"].size
        n_frames = ds.dimensions["time"].size
        if n_frames == 0:
            raise ExportError(f"{str(run)!r} has no saved frames")
        stem = default_name(run) if name is None else name
        names = [frame_name(stem, i, n_frames) for i in range(n_frames)]
        problem = _targets_problem(run, out_dir, [*names, f"{stem}.pvd"])
        if problem:
            raise ExportError(problem, usage=True)
        frame_vars = [name for name, var in ds.variables.items()
                      if var.dimensions == ("particle", "time")
                      and name not in ("x", "y", "u", "v")]
        static = {name: np.ascontiguousarray(var[:]) for name, var in ds.variables.items()
                  if var.dimensions == ("particle",) and name not in _NOT_EXPORTED}
        cells = [meshio.CellBlock("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
        has_step = "step" in ds.variables
        made = make_dirs(out_dir)
        tmp = None
        try:
            tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(out_dir / f"{stem}.export"),
                                        suffix=".tmp", dir=out_dir))
            entries = []
            for i, name in enumerate(names):
                _check_stop(stop)
                mesh = _frame_mesh(ds, i, static, frame_vars, cells)
                meshio.vtu.write(str(tmp / name), mesh, binary=True, compression="zlib")
                t = float(ds["time"][i])
                _add_field_data(tmp / name, t, ds["step"][i] if has_step else None)
                entries.append((t, name))
            _write_pvd(tmp / f"{stem}.pvd", entries)
            _check_stop(stop)  # the last point at which nothing is in place yet
            mode = file_mode()
            for path in tmp.iterdir():
                os.chmod(path, mode)
            for _, name in entries:  # the frames first, the series that lists them last
                os.replace(tmp / name, out_dir / name)
            os.replace(tmp / f"{stem}.pvd", out_dir / f"{stem}.pvd")
        except BaseException:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
            remove_made_dirs(made)  # only those export made, and only while empty
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    keep = {name for _, name in entries}
    src = os.stat(run)
    pattern = re.compile(rf"{re.escape(stem)}_\d{{4,}}\.vtu")
    for old in out_dir.iterdir():
        if pattern.fullmatch(old.name) and old.name not in keep and old.is_file():
            st = old.stat()
            if (st.st_dev, st.st_ino) != (src.st_dev, src.st_ino):
                old.unlink()
    return out_dir / f"{stem}.pvd"

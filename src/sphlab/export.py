"""Export a run record to VTK for ParaView and VisIt: one ``.vtu`` per frame + a ``.pvd``.

``export_vtk("run.nc", "out/")`` writes ``out/run_0000.vtu``, ``out/run_0001.vtu``, ...
(one VTK XML unstructured grid per saved frame, a vertex cell per particle) and
``out/run.pvd``, the time series that ParaView and VisIt open as one dataset with the
frames' times (s).

What each ``.vtu`` holds, taken from the record without conversion:

- points: (x, y, 0) in m, one per particle slot of the record (so point i is particle i
  in every frame, as ParaView's temporal filters expect);
- point data ``velocity``: (u, v, 0) in m s-1, a 3-component vector;
- point data for every other (particle, time) variable of the record: ``rho``
  (kg m-3) and, where present, ``active`` (1 while the slot holds a particle; empty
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

Output: the directory is made if missing; an existing path that is not a directory is
refused (:class:`ExportError`). Every file is first written into a hidden temporary
directory inside the output directory and moved into place only when complete, the
``.pvd`` last, so an interrupted export leaves no half-written file (at most some
complete ``.vtu`` files of the new export beside an older ``.pvd``). Frame files of an
earlier export of the same name that the new one does not have are removed.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import netCDF4
import numpy as np

from sphlab.io import file_mode

REQUIRED = ("x", "y", "u", "v", "time")


#: record variables that describe the run's bookkeeping, not the particles
_NOT_EXPORTED = ("bin_position",)


class ExportError(Exception):
    """An export that cannot be done; ``usage`` is True when the arguments are at fault
    (an output path that is not a directory), False for a bad input file."""

    def __init__(self, message: str, *, usage: bool = False):
        super().__init__(message)
        self.usage = usage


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


def export_vtk(run: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Write the frames of run record ``run`` as ``.vtu`` files and a ``.pvd`` series
    into ``out_dir`` (see the module docstring); return the ``.pvd`` path.

    Raises :class:`ExportError` for an output path that exists and is not a directory
    (``usage=True``) or an input that is not a sphlab run record.
    """
    import meshio

    run, out_dir = Path(run), Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ExportError(f"--output {str(out_dir)!r} exists and is not a directory",
                          usage=True)
    try:
        ds = netCDF4.Dataset(run, "r")
    except OSError as exc:
        raise ExportError(f"{str(run)!r} is not a netCDF file ({exc})") from exc
    with ds:
        ds.set_auto_mask(False)
        missing = [v for v in REQUIRED if v not in ds.variables]
        if missing or "particle" not in ds.dimensions or "time" not in ds.dimensions:
            raise ExportError(f"{str(run)!r} is not a sphlab run record "
                              f"(it lacks {missing or ['the particle/time dimensions']})")
        n = ds.dimensions["particle"].size
        n_frames = ds.dimensions["time"].size
        if n_frames == 0:
            raise ExportError(f"{str(run)!r} has no saved frames")
        frame_vars = [name for name, var in ds.variables.items()
                      if var.dimensions == ("particle", "time")
                      and name not in ("x", "y", "u", "v")]
        static = {name: np.ascontiguousarray(var[:]) for name, var in ds.variables.items()
                  if var.dimensions == ("particle",) and name not in _NOT_EXPORTED}
        cells = [meshio.CellBlock("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
        has_step = "step" in ds.variables
        stem = run.stem
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{stem}.export.", suffix=".tmp", dir=out_dir))
        try:
            entries = []
            for i in range(n_frames):
                mesh = _frame_mesh(ds, i, static, frame_vars, cells)
                name = frame_name(stem, i, n_frames)
                meshio.vtu.write(str(tmp / name), mesh, binary=True, compression="zlib")
                t = float(ds["time"][i])
                _add_field_data(tmp / name, t, ds["step"][i] if has_step else None)
                entries.append((t, name))
            _write_pvd(tmp / f"{stem}.pvd", entries)
            mode = file_mode()
            for path in tmp.iterdir():
                os.chmod(path, mode)
            for _, name in entries:  # the frames first, the series that lists them last
                os.replace(tmp / name, out_dir / name)
            os.replace(tmp / f"{stem}.pvd", out_dir / f"{stem}.pvd")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    keep = {name for _, name in entries}
    pattern = re.compile(rf"{re.escape(stem)}_\d{{4,}}\.vtu")
    for old in out_dir.iterdir():
        if pattern.fullmatch(old.name) and old.name not in keep and old.is_file():
            old.unlink()
    return out_dir / f"{stem}.pvd"


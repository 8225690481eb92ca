"""Restart state on disk: checkpoints of a running run, and the end state of a finished one.

With ``time.checkpoint_every`` set, the run record of ``run.nc`` is built in
``run.nc.partial`` (frames as they are made) and a checkpoint ``run.nc.checkpoint`` is
written every ``checkpoint_every`` wall seconds and when the run is stopped by SIGTERM
or SIGHUP. The checkpoint (a NumPy ``.npz`` written atomically) holds everything the next
step depends on: the particle arrays in the order the kernels sum in, the sources'
counters, the fluxes, the energy reference, the step and the number of frames already in
the partial record. ``sphlab run ... --resume`` continues from it, bit for bit.

A finished record keeps its end state too (:func:`end_state_attrs`,
:func:`state_from_record`): the position of each particle in the kernels' order after the
last step (variable ``bin_position``) and the counters (attribute ``restart_state``), so
``sphlab run --extend run.nc --set time.t_end=...`` continues it as if it had run longer.
Extending reads only the attributes, ``bin_position``, the static variables and the last
frame (memory: one frame), and checks every other frame readable one block at a time.
An extension with ``time.checkpoint_every`` is checkpointed and resumed as a run is; its
checkpoint names the record it extends (``origin``), so a checkpoint of a run is not taken
for one of an extension, or the other way round.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from pathlib import Path

import numpy as np

from sphlab.particles import STATE_FIELDS, Particles
from sphlab.config import RESUMABLE_CHANGES
from sphlab.io import dtype_kind, write_atomically
from sphlab.paths import sibling
from sphlab.plan import RunPlan
from sphlab.simulation import RunState

FORMAT = "sphlab-checkpoint-1"
CHECKPOINT_SUFFIX = ".checkpoint"
PARTIAL_SUFFIX = ".partial"


class CheckpointError(ValueError):
    """A checkpoint or record that cannot be resumed from (corrupt, foreign, mismatched).
    ``foreign``: the checkpoint was read and belongs to another run (another format,
    config, origin or particle count), so nothing of this run's work is in it; an
    unreadable file or an I/O error is not foreign (it may be this run's, or in use)."""

    def __init__(self, message: str, foreign: bool = False):
        super().__init__(message)
        self.foreign = foreign


class CheckpointInTheWay(ValueError):
    """A run started afresh (no ``resume``) on an output whose checkpoint of an unfinished
    run is on disk: refused, so that no work is thrown away unasked."""

    def __init__(self, ckpt: Path, partial: Path, out: Path):
        self.checkpoint, self.partial = ckpt, partial
        super().__init__(
            f"{str(ckpt)!r} holds the checkpoint of an unfinished run of {str(out)!r}"
            + (f" (with its partial record {str(partial)!r})" if os.path.lexists(partial)
               else "")
            + "; expected --resume to go on from it, or remove it to start afresh")


def refuse_unresumed(ckpt: Path, partial: Path, out: Path, resume: bool) -> None:
    """Raise :class:`CheckpointInTheWay` when a run that is not resumed would overwrite
    the checkpoint ``ckpt`` of ``out``."""
    if not resume and os.path.lexists(ckpt):
        raise CheckpointInTheWay(ckpt, partial, out)


class RecordError(ValueError):
    """A run record that cannot be extended (missing, unreadable, incomplete); the message
    names the file and says what is wrong."""


def _counters(state: RunState, elapsed: float = 0.0) -> dict:
    return {
        "step": state.step, "n_frames": state.n_frames, "mass_in": state.mass_in,
        "mass_out": state.mass_out, "e0": None if math.isnan(state.e0) else state.e0,
        "max_neighbors": state.max_neighbors, "wall_seconds": state.wall_seconds + elapsed,
        "sources": [[src.travelled, src.n_emitted, src.n_skipped, src.mass_emitted]
                    for src in state.sources],
        "next_serial": None if state.serial is None else state.next_serial,
    }


def _apply_counters(state: RunState, c: dict) -> None:
    state.step, state.n_frames = int(c["step"]), int(c["n_frames"])
    state.mass_in, state.mass_out = float(c["mass_in"]), float(c["mass_out"])
    state.e0 = math.nan if c["e0"] is None else float(c["e0"])
    state.max_neighbors = int(c["max_neighbors"])
    state.wall_seconds = float(c["wall_seconds"])
    for src, (travelled, emitted, skipped, mass) in zip(state.sources, c["sources"]):
        src.travelled, src.n_emitted = float(travelled), int(emitted)
        src.n_skipped, src.mass_emitted = int(skipped), float(mass)
    if state.serial is not None:  # the particles' serial numbers (a run with sources)
        nxt = c["next_serial"]
        if not isinstance(nxt, int) or nxt <= int(state.serial.max(initial=-1)):
            raise ValueError(f"next_serial {nxt!r}: expected an integer above every "
                             "serial number in use")
        state.next_serial = nxt


def save(path: str | os.PathLike, plan: RunPlan, state: RunState,
         elapsed: float = 0.0, origin: dict | None = None) -> Path:
    """Write the checkpoint of ``state`` (taken at the top of ``state.step``; ``elapsed``
    wall seconds since the state's ``wall_seconds`` were counted) atomically. ``origin``
    describes the record an extension continues (None for a run)."""
    path = Path(path)
    meta = {"format": FORMAT, "config": plan.cfg.results_dict(),
            "n_capacity": plan.n_capacity, **_counters(state, elapsed)}
    if origin is not None:
        meta["origin"] = origin
    buf = io.BytesIO()
    extra = {} if state.serial is None else {"serial": state.serial}
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
             **{name: getattr(state.particles, name) for name in STATE_FIELDS}, **extra)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())

    write_atomically(path, write)
    return path


def load(path: str | os.PathLike, plan: RunPlan, origin: dict | None = None) -> RunState:
    """The state saved in checkpoint ``path``, checked against ``plan`` (same config up to
    :data:`RESUMABLE_CHANGES`, same capacity) and ``origin`` (None for a run, the extended
    record's description for an extension); CheckpointError otherwise."""
    try:
        if os.path.getsize(path) == 0:
            raise CheckpointError(f"{path}: the checkpoint is empty (0 bytes); remove it "
                                  "and its partial record to start afresh")
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            arrays = {name: np.array(z[name]) for name in STATE_FIELDS}
            serial = np.array(z["serial"]) if "serial" in z.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            UnicodeDecodeError) as exc:
        if isinstance(exc, CheckpointError):
            raise
        # numpy takes a file that is no archive for pickled data, and offers to load it
        # unsafely: a checkpoint is never pickled, so that is not said
        why = "not a NumPy .npz archive" if "pickle" in str(exc) else str(exc)
        raise CheckpointError(f"{path}: not a readable sphlab checkpoint ({why})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise CheckpointError(f"{path}: format {got!r}; expected {FORMAT!r}", foreign=True)
    if meta.get("config") != plan.cfg.results_dict():
        raise CheckpointError(f"{path}: made for another config (only "
                              f"{', '.join(RESUMABLE_CHANGES)} may change on resume); "
                              "remove it to start afresh", foreign=True)
    if meta.get("origin") != origin:
        made = "an extension of a record" if meta.get("origin") is not None else "a run"
        want = "an extension of a record" if origin is not None else "a run"
        if meta.get("origin") is not None and origin is not None:
            made, want = "an extension of another record", "this extension"
        raise CheckpointError(f"{path}: made for {made}, not for {want}; remove it "
                              "to start afresh", foreign=True)
    n = plan.n_capacity
    if meta.get("n_capacity") != n or any(a.shape != (n,) for a in arrays.values()):
        raise CheckpointError(f"{path}: holds {meta.get('n_capacity')} particles; the run "
                              f"has {n}", foreign=True)
    # serial numbers: with sources (none in a checkpoint of an older sphlab, whose
    # partial record has none either: the resume checks that they agree)
    if serial is not None and (not plan.sources or serial.shape != (n,)
                               or serial.dtype.kind not in "iu"):
        raise CheckpointError(f"{path}: holds serial numbers of shape {serial.shape}, dtype "
                              f"{serial.dtype}; expected {n} integers, and only for a run "
                              "with sources; remove it to start afresh")
    step = meta.get("step")
    if not isinstance(step, int) or not 0 <= step <= plan.n_steps:
        raise CheckpointError(f"{path}: step {step!r} outside 0..{plan.n_steps}")
    particles = plan.particles.copy()
    for name, a in arrays.items():
        setattr(particles, name, a.astype(getattr(particles, name).dtype, copy=False))
    state = RunState(particles=particles, sources=plan.new_sources(),
                     serial=None if serial is None else serial.astype(np.int64))
    try:
        _apply_counters(state, meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: its counters are incomplete or not numbers "
                              f"({type(exc).__name__}: {exc})") from None
    return state


#: values read at once when checking a record readable (8 MB of float64)
_BLOCK_VALUES = 2**20


def held_by_a_writer(path: str | os.PathLike) -> bool:
    """Whether a process holds ``path`` locked (HDF5 locks a file it writes): a partial
    record some run is still writing or finishing. False for a missing file."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # (closing releases a lock taken here)
    return False


def unreadable(path: str | os.PathLike, n_frames: int | None = None) -> str:
    """Why the netCDF file ``path`` cannot be read in full ('' if it can): every attribute
    and every variable is read once, the variables along ``time`` for their first
    ``n_frames`` entries (all when None) a block of frames at a time, so that memory stays
    at about 8 MB whatever the record's size. A corrupt compressed chunk (zlib checks
    each one) or broken metadata is found here rather than by a later reader."""
    import netCDF4

    name = None
    try:
        with netCDF4.Dataset(path, "r") as ds:
            ds.set_auto_mask(False)
            for key in ds.ncattrs():
                ds.getncattr(key)
            size = ds.dimensions["time"].size if "time" in ds.dimensions else 0
            n = size if n_frames is None else min(n_frames, size)
            for var in ds.variables.values():
                name = var.name  # named in the message if reading it fails
                var.set_var_chunk_cache(size=0)  # each chunk is read once: no cache
                for key in var.ncattrs():
                    var.getncattr(key)
                if "time" not in var.dimensions:
                    var[...]
                    continue
                axis = var.dimensions.index("time")
                per_frame = max(1, int(np.prod([d for i, d in enumerate(var.shape)
                                                if i != axis])))
                block = max(1, _BLOCK_VALUES // per_frame)
                for start in range(0, n, block):
                    index = [slice(None)] * var.ndim
                    index[axis] = slice(start, min(n, start + block))
                    var[tuple(index)]
    except (OSError, RuntimeError, ValueError, KeyError, TypeError, IndexError,
            UnicodeDecodeError, MemoryError) as exc:
        where = f" (variable {name!r})" if name is not None else ""
        return f"{str(exc) or type(exc).__name__}{where}"
    return ""


def end_state_attrs(state: RunState, elapsed: float = 0.0) -> tuple[np.ndarray, str]:
    """(bin_position, restart_state JSON) of a finished run: the kernels' order (position
    of each record index) and the counters (its wall seconds: the earlier parts' and
    ``elapsed``, this invocation's, so that an extension adds to the total)."""
    position = np.empty(len(state.particles), dtype=np.int64)
    position[state.particles.id] = np.arange(len(state.particles))
    return position, json.dumps(_counters(state, elapsed))


def state_from_record(ds, plan: RunPlan, where: str = "the record") -> RunState:
    """The end state of a finished record (an open ``netCDF4.Dataset``), to continue it
    under ``plan`` (the same run with a later t_end): positioned after the sort and frame
    of its last step. Only the static variables, ``bin_position`` and the last frame are
    read. RecordError (naming ``where``) when the record lacks or garbles any of them."""
    ds.set_auto_mask(False)
    attrs = set(ds.ncattrs())
    if "bin_position" not in ds.variables or "restart_state" not in attrs:
        raise RecordError(f"{where} has no end state (bin_position, restart_state); it was "
                          "written by an older sphlab or did not finish")
    text = ds.getncattr("restart_state")
    try:
        counters = json.loads(text) if isinstance(text, str) else None
    except ValueError as exc:
        raise RecordError(f"{where}: its attribute 'restart_state' is not valid JSON "
                          f"({exc})") from None
    if not isinstance(counters, dict):
        raise RecordError(f"{where}: its attribute 'restart_state' is {_show(text)}; "
                          "expected a JSON object of the run's counters")
    n = plan.n_capacity
    missing = [v for v in ("x", "y", "u", "v") if v not in ds.variables]
    if missing:
        raise RecordError(f"{where} lacks the variables {missing}")
    n_frames = ds.dimensions["time"].size if "time" in ds.dimensions else 0
    if n_frames < 1:
        raise RecordError(f"{where} has no saved frames")
    if "particle" not in ds.dimensions or ds.dimensions["particle"].size != n:
        got = ds.dimensions["particle"].size if "particle" in ds.dimensions else None
        raise RecordError(f"{where} holds {got} particles; its config makes {n}")

    def read(name, last=False):
        var = ds[name]
        want = ("particle", "time") if last else ("particle",)
        if var.dimensions != want:
            raise RecordError(f"{where}: variable {name!r} has dimensions {var.dimensions}; "
                              f"expected {want}")
        return np.asarray(var[:, n_frames - 1] if last else var[:])

    try:
        position = read("bin_position").astype(np.int64)
        if np.sort(position).tolist() != list(range(n)):
            raise RecordError(f"{where}: bin_position is not a permutation of the {n} "
                              "particles")
        order = np.empty(n, dtype=np.int64)
        order[position] = np.arange(n)  # order[i] = record index at kernel position i
        last = {name: read(name, last=True) for name in ("x", "y", "u", "v")}
        last["active"] = (read("active", last=True) if "active" in ds.variables
                          else np.ones(n, dtype=np.int8))
        p: Particles = plan.particles.copy()
        for name in STATE_FIELDS:
            src = last.get(name)
            if src is None:
                src = (read(name) if name in ds.variables and name != "id"
                       else getattr(p, name))
            if name == "id":
                src = np.arange(n)
            setattr(p, name, np.ascontiguousarray(np.asarray(src)[order]).astype(
                getattr(p, name).dtype))
        serial = None  # a record of a run with sources numbers its particles (one of
        if plan.sources and "serial" in ds.variables:  # an older sphlab does not)
            if dtype_kind(ds["serial"]) not in "iu":
                raise RecordError(f"{where}: variable 'serial' is not an integer type")
            serial = read("serial", last=True).astype(np.int64)
    except (OSError, RuntimeError) as exc:  # netCDF: a chunk that does not decompress
        raise RecordError(f"{where} cannot be read ({exc})") from None
    state = RunState(particles=p, sources=plan.new_sources(), frame_written=True,
                     serial=serial)
    try:
        _apply_counters(state, counters)
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordError(f"{where}: its attribute 'restart_state' lacks a counter or has "
                          f"one that is not a number ({type(exc).__name__}: {exc})") from None
    if "step" in ds.variables:  # the end state is the last frame's step
        try:
            last_step = np.asarray(ds["step"][n_frames - 1]).item()
        except (OSError, RuntimeError, IndexError) as exc:
            raise RecordError(f"{where}: its variable 'step' cannot be read ({exc})") from None
        if last_step != state.step:
            raise RecordError(f"{where}: its end state (restart_state) is at step "
                              f"{state.step}, its last frame at step {_show(last_step)}; "
                              "expected the same step")
    state.n_frames = n_frames
    return state


def _show(value) -> str:
    text = repr(value.item() if isinstance(value, np.generic) else value)
    return text if len(text) <= 120 else text[:117] + "..."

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
from sphlab.io import write_atomically
from sphlab.paths import sibling
from sphlab.plan import RunPlan
from sphlab.simulation import RunState

FORMAT = "sphlab-checkpoint-1"
CHECKPOINT_SUFFIX = ".checkpoint"
PARTIAL_SUFFIX = ".partial"
#: config keys that may differ between a checkpoint and the run resuming it
RESUMABLE_CHANGES = ("time.checkpoint_every",)


class CheckpointError(ValueError):
    """A checkpoint or record that cannot be resumed from (corrupt, foreign, mismatched)."""


def _comparable_config(cfg_dict: dict) -> dict:
    out = json.loads(json.dumps(cfg_dict))
    for key in RESUMABLE_CHANGES:
        section, name = key.split(".")
        out.get(section, {}).pop(name, None)
    return out


def _counters(state: RunState, elapsed: float = 0.0) -> dict:
    return {
        "step": state.step, "n_frames": state.n_frames, "mass_in": state.mass_in,
        "mass_out": state.mass_out, "e0": None if math.isnan(state.e0) else state.e0,
        "max_neighbors": state.max_neighbors, "wall_seconds": state.wall_seconds + elapsed,
        "sources": [[src.travelled, src.n_emitted, src.n_skipped, src.mass_emitted]
                    for src in state.sources],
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


def save(path: str | os.PathLike, plan: RunPlan, state: RunState,
         elapsed: float = 0.0) -> Path:
    """Write the checkpoint of ``state`` (taken at the top of ``state.step``; ``elapsed``
    wall seconds since the state's ``wall_seconds`` were counted) atomically."""
    path = Path(path)
    meta = {"format": FORMAT, "config": _comparable_config(plan.cfg.to_dict()),
            "n_capacity": plan.n_capacity, **_counters(state, elapsed)}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
             **{name: getattr(state.particles, name) for name in STATE_FIELDS})

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())

    write_atomically(path, write)
    return path


def load(path: str | os.PathLike, plan: RunPlan) -> RunState:
    """The state saved in checkpoint ``path``, checked against ``plan`` (same config up to
    :data:`RESUMABLE_CHANGES`, same capacity); CheckpointError otherwise."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            arrays = {name: np.array(z[name]) for name in STATE_FIELDS}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: not a readable sphlab checkpoint ({exc})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {meta.get('format')!r}; expected {FORMAT!r}")
    if meta["config"] != _comparable_config(plan.cfg.to_dict()):
        raise CheckpointError(f"{path}: made for another config (only "
                              f"{', '.join(RESUMABLE_CHANGES)} may change on resume); "
                              "remove it to start afresh")
    n = plan.n_capacity
    if meta["n_capacity"] != n or any(a.shape != (n,) for a in arrays.values()):
        raise CheckpointError(f"{path}: holds {meta['n_capacity']} particles; the run has {n}")
    if not 0 <= meta["step"] <= plan.n_steps:
        raise CheckpointError(f"{path}: step {meta['step']} outside 0..{plan.n_steps}")
    particles = plan.particles.copy()
    for name, a in arrays.items():
        setattr(particles, name, a.astype(getattr(particles, name).dtype, copy=False))
    state = RunState(particles=particles, sources=plan.new_sources())
    _apply_counters(state, meta)
    return state


def end_state_attrs(state: RunState) -> tuple[np.ndarray, str]:
    """(bin_position, restart_state JSON) of a finished run: the kernels' order (position
    of each record index) and the counters."""
    position = np.empty(len(state.particles), dtype=np.int64)
    position[state.particles.id] = np.arange(len(state.particles))
    return position, json.dumps(_counters(state))


def state_from_record(ds, plan: RunPlan) -> RunState:
    """The end state of a finished record (an xarray Dataset), to continue it under
    ``plan`` (the same run with a later t_end): positioned after the sort and frame of its
    last step."""
    if "bin_position" not in ds or "restart_state" not in ds.attrs:
        raise CheckpointError("the record has no end state (bin_position, restart_state); "
                              "it was written by an older sphlab or did not finish")
    counters = json.loads(ds.attrs["restart_state"])
    n = plan.n_capacity
    position = ds["bin_position"].values.astype(np.int64)
    if position.shape != (n,) or sorted(position.tolist()) != list(range(n)):
        raise CheckpointError(f"bin_position is not a permutation of the {n} particles")
    order = np.empty(n, dtype=np.int64)
    order[position] = np.arange(n)  # order[i] = record index at kernel position i
    last = {name: ds[name].isel(time=-1).values for name in ("x", "y", "u", "v")}
    last["active"] = (ds["active"].isel(time=-1).values if "active" in ds
                      else np.ones(n, dtype=np.int8))
    p: Particles = plan.particles.copy()
    for name in STATE_FIELDS:
        src = last.get(name)
        if src is None:
            src = ds[name].values if name in ds and name != "id" else getattr(p, name)
        if name == "id":
            src = np.arange(n)
        setattr(p, name, np.ascontiguousarray(np.asarray(src)[order]).astype(
            getattr(p, name).dtype))
    state = RunState(particles=p, sources=plan.new_sources(), frame_written=True)
    _apply_counters(state, counters)
    state.n_frames = ds.sizes["time"]
    return state

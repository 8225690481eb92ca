"""Config -> plan -> simulation -> run record: the calls behind ``sphlab run``.

:func:`simulate` runs a config into a new record (or resumes it from its checkpoint);
:func:`extend` continues a finished record to a later ``t_end``. Both write atomically:
the record is built under another name and moved into place only when complete.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from sphlab import __version__, checkpoint, provenance
from sphlab.config import SimConfig
from sphlab.io import RunWriter, file_mode
from sphlab.limits import Limits
from sphlab.load import config_from_dict
from sphlab.paths import sibling, temp_prefix
from sphlab.plan import RunPlan, make_plan
from sphlab.simulation import RunResult, RunState, initial_state, run
from sphlab.spec import ConfigError, to_plain

#: signals after which a run with checkpoints keeps its checkpoint (others remove it)
_KEEP_ON = (1, 15)  # SIGHUP, SIGTERM


def run_attributes(plan: RunPlan, command: str | None = None) -> dict:
    """Global attributes of a run record: CF metadata and every parameter, from the plan."""
    cfg = plan.cfg
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    b = plan.boundary
    attrs = {
        "Conventions": "CF-1.11",
        "featureType": "trajectory",
        "title": f"sphlab {cfg.scenario} run (2D SPH, seed method"
        + (")" if plan.density_name == "seed" else " with the number-density form of Eq. 2)"),
        "institution": "sphlab",
        "source": f"sphlab {__version__}: 2D smoothed particle hydrodynamics, spatially hashed",
        "history": f"{now} created by {command or 'sphlab'}",
        "references": "Bindel, D., SPH notes (CS 5220, Cornell); Martin & Moyce (1952), "
        "doi:10.1098/rsta.1952.0006",
        "comment": "Each frame holds positions, velocities and the density of that "
        "configuration (" + ("seed Eq. 2" if plan.density_name == "seed" else
                             "the number-density form of seed Eq. 2") + "); frame n+1 "
        "follows from frame n by the seed's Eq. 1-8 applied save_every times.",
        "sphlab_version": __version__,
        "scenario": cfg.scenario,
        "kappa": plan.kappa,
        "mu": plan.mu,
        "density_formulation": plan.density_name,
        "beta": b.beta,
        "h": plan.h,
        "spacing": plan.spacing,
        "dt": plan.dt,
        "dt_rule": "given" if cfg.time.dt is not None else f"default_dt(cfl={cfg.time.cfl})",
        "t_end": cfg.time.t_end,
        "n_steps": plan.n_steps,
        "save_every": plan.save_every,
        "g": list(plan.forcing.gravity),
        "domain": list(b.box),
        "boundary": b.kind,
        "N": plan.n_capacity,
        "mass_rule": cfg.particles.mass,
        "mass_scale": list(plan.mass_scale),
        "fluid_names": ",".join(f.name for f in cfg.fluids),
        "fluid_rho0": [float(r) for r in plan.rho0_of_fluid],
        "fluid_area": list(plan.fluid_area),
        "max_density_ratio": plan.checks.max_density_ratio,
        "energy_check": plan.checks.energy_text,
        "config": cfg.to_yaml(),
        "obstacles": json.dumps([{k: v for k, v in to_plain(ob).items() if v is not None}
                                 for ob in (plan.obstacles.configs if plan.obstacles else ())]),
        "open_sides": ",".join(side for side, on in zip(("left", "right"),
                                                        (b.open_left, b.open_right))
                               if on) or "none",
        "n_capacity": plan.n_capacity,
        "n_initial": plan.n_initial,
        "forcing": json.dumps(cfg.to_dict()["forcing"]),
        "status": "running",
        "unstable_step": -1,
        "unstable_reason": "",
    }
    for key, value in cfg.to_dict()[cfg.scenario].items():
        attrs[f"{cfg.scenario}_{key}"] = value
    attrs.update(provenance.run_provenance())  # versions, git commit, CPU, threads, date
    return attrs


class Stopped(Exception):
    """A run stopped by a signal; ``checkpoint`` is the restart file kept, or None;
    ``discarded`` the step of this run's checkpoint removed with it (a Ctrl-C aborts the
    run), or None."""

    def __init__(self, signum: int, checkpoint: Path | None, discarded: int | None = None):
        super().__init__(f"stopped by signal {signum}")
        self.signum = signum
        self.checkpoint = checkpoint
        self.discarded = discarded


class Failed(Exception):
    """A run that failed with an error of its environment (the disk filled, memory ran
    out) after a checkpoint was saved: the checkpoint of ``step`` and the partial record
    are kept, for ``--resume`` once the cause is fixed. ``__cause__`` is the error."""

    def __init__(self, error: BaseException, checkpoint: Path, partial: Path, step: int):
        super().__init__(f"{type(error).__name__}: {error}")
        self.error, self.checkpoint, self.partial, self.step = error, checkpoint, partial, step


#: errors of the environment, after which a saved checkpoint is kept (raised as Failed)
_ENVIRONMENT_ERRORS = (OSError, RuntimeError, MemoryError)  # netCDF: RuntimeError


class _GuardedSink:
    """The writer's frames written inside the stop flag's critical section."""

    def __init__(self, writer: RunWriter, stop):
        self.writer, self.stop = writer, stop

    def write_frame(self, *args, **kwargs) -> None:
        with _critical(self.stop):
            self.writer.write_frame(*args, **kwargs)


def _critical(stop):
    section = getattr(stop, "critical", None)
    return section() if section is not None else contextlib.nullcontext()


@contextlib.contextmanager
def _cleanup(stop):
    """Removing what a failed run wrote: a signal waits until it is done (and the
    exception already on its way out is the one that propagates)."""
    try:
        with _critical(stop):
            yield
    except BaseException as exc:  # noqa: BLE001 - a deferred signal; the first error wins
        if exc.__class__.__name__ != "Interrupted":
            raise


def simulate(cfg: SimConfig, path: str | os.PathLike,
             progress: Callable[[int, int], None] | None = None,
             command: str | None = None, *, stop=None, resume: bool = False,
             limits: Limits | None = None) -> RunResult:
    """Run ``cfg`` and write its run record to ``path`` (atomically).

    An unstable run is still written, with ``status = "unstable"``; the result says so.
    ``stop()`` (e.g. a :class:`sphlab.signals.StopFlag`) is asked between steps; a stopped
    run raises :class:`Stopped`, keeping a checkpoint when ``time.checkpoint_every`` is set
    and the signal was SIGTERM or SIGHUP, or (any signal) when the run was resumed from a
    checkpoint. ``resume`` continues from that checkpoint when there is one (and starts
    afresh when there is none). ``limits`` bound the work (:class:`sphlab.limits.Limits`;
    the defaults when None).
    """
    path = Path(path)
    ckpt = sibling(path, checkpoint.CHECKPOINT_SUFFIX)
    partial = sibling(path, checkpoint.PARTIAL_SUFFIX)
    checkpoint.refuse_unresumed(ckpt, partial, path, resume)
    resumed = resume and os.path.lexists(ckpt)
    plan = make_plan(cfg, limits, output=path, held=_on_disk(partial) if resumed else 0.0)
    keep = plan.checkpoint_every is not None
    made = _missing_dirs(path.parent)  # made by the writer; removed again if nothing is written
    try:
        if resumed:
            state = checkpoint.load(ckpt, plan)
            writer = _reopen_partial(path, partial, ckpt, state, stop, command, plan.cfg)
        else:
            state = initial_state(plan)
            with _critical(stop):
                writer = RunWriter(path, plan.particles, run_attributes(
                    plan, command or " ".join(sys.argv)), partial=partial if keep else None,
                    serial=state.serial is not None)
                _register(stop, writer.tmp, ckpt if keep else None, *made[::-1])
        saver = (_Saver(plan, writer, ckpt, stop, step=state.step if resumed else None)
                 if keep or resumed else None)
        return _drive(plan, writer, state, progress, stop, saver, resumed=resumed)
    except BaseException:
        _remove_empty(made)
        raise


def _missing_dirs(folder: Path) -> list[Path]:
    """The directories of ``folder`` that do not exist yet, outermost first."""
    missing = []
    folder = Path(os.path.abspath(folder))
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing[::-1]


def _remove_empty(dirs: list[Path]) -> None:
    """Remove the directories a command made, innermost first, while they are empty
    (one that holds a kept checkpoint stays)."""
    for d in reversed(dirs):
        try:
            d.rmdir()
        except OSError:
            return


class _Saver:
    """The checkpoint callback: the partial record flushed, then the state saved.
    ``step`` is the step of the checkpoint on disk that belongs to this run (the one
    resumed from, then each one saved), None while there is none."""

    def __init__(self, plan: RunPlan, writer: RunWriter, ckpt: Path, stop,
                 origin: dict | None = None, step: int | None = None):
        self.plan, self.writer, self.ckpt, self.stop, self.origin = plan, writer, ckpt, stop, origin
        self.step = step

    def __call__(self, s: RunState, elapsed: float) -> None:
        with _critical(self.stop):
            self.writer.sync()
            checkpoint.save(self.ckpt, self.plan, s, elapsed, origin=self.origin)
            if self.step is None:  # from now on a repeated signal keeps the work, when
                keep = getattr(self.stop, "keep_on_abort", None)  # a single one would
                if keep is not None:
                    keep(self.ckpt, self.writer.tmp, signals=_KEEP_ON)
            self.step = s.step


def _on_disk(path: Path) -> float:
    """Bytes ``path`` takes on its disk (0 if it is not there): what a resume that
    continues it needs no more of."""
    try:
        return float(os.stat(path).st_blocks * 512)
    except OSError:
        return 0.0


def _reopen_partial(path: Path, partial: Path, ckpt: Path, state: RunState, stop,
                    command: str | None, cfg: SimConfig) -> RunWriter:
    """The partial record of checkpoint ``ckpt``, checked readable up to the frames the
    checkpoint counts and made for the same run (:func:`_partial_made_for`), and reopened
    to continue at ``state``. The files are not registered for removal by a repeated
    signal: they hold the work of an earlier invocation."""
    if not os.path.lexists(partial):
        raise checkpoint.CheckpointError(f"{ckpt}: its partial record {partial} is gone")
    keep = getattr(stop, "keep_on_abort", None)
    if keep is not None:  # a repeated signal leaves them, and says so
        keep(ckpt, partial)
    if checkpoint.held_by_a_writer(partial):  # a run still writing it, or finishing
        raise checkpoint.CheckpointError(
            f"{partial}: locked by a process writing it (the run of {path} still going, or "
            "still saving its last checkpoint after a stop?); resume when it has ended")
    again = f"remove it and {str(ckpt)!r} to start afresh"
    problem = checkpoint.unreadable(partial, state.n_frames)
    if problem:
        raise checkpoint.CheckpointError(f"{partial}: the partial record cannot be read "
                                         f"({problem}); {again}")
    problem = _partial_made_for(partial, cfg)
    if problem:
        raise checkpoint.CheckpointError(f"{partial}: not the partial record of checkpoint "
                                         f"{ckpt} ({problem}); {again}")
    with _critical(stop):
        try:
            writer = RunWriter.reopen(path, partial, state.n_frames)
        except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
            raise checkpoint.CheckpointError(
                f"{partial}: the partial record does not open ({exc}); {again}") from None
        if writer.has_serial != (state.serial is not None):
            writer.release()  # the files stay: they are the earlier work
            raise checkpoint.CheckpointError(
                f"{ckpt}: {'lacks' if writer.has_serial else 'has'} the particles' serial "
                f"numbers, its partial record {'has' if writer.has_serial else 'lacks'} "
                f"them; {again}")
        now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        writer.set_attrs({"history": f"{writer.ds.getncattr('history')}\n{now} resumed "
                          f"at step {state.step} by {command or ' '.join(sys.argv)} "
                          f"({provenance.summary()})"})
    return writer


def _partial_made_for(partial: Path, cfg: SimConfig) -> str | None:
    """Why ``partial`` is not a record of the run of ``cfg`` (None when it is): its config
    (the record's attribute) must give the same results as the run's
    (:meth:`SimConfig.results_dict`: the checkpoint's own test). Without this, frames of
    another run would precede the resumed ones in a record that reads as whole. Its
    status is not asked: a run whose record failed to close (a full disk) has marked it
    finished and is resumed from its checkpoint."""
    import netCDF4
    import yaml

    try:
        with netCDF4.Dataset(partial, "r") as ds:
            text = ds.getncattr("config") if "config" in ds.ncattrs() else None
    except (OSError, RuntimeError, ValueError, UnicodeDecodeError) as exc:
        return f"its attributes cannot be read: {exc}"
    try:
        made = config_from_dict(yaml.safe_load(str(text))).results_dict()
    except (KeyError, ConfigError, TypeError, ValueError, yaml.YAMLError) as exc:
        return f"its attribute 'config' is not a config: {type(exc).__name__}"
    ours = cfg.results_dict()
    if made != ours:
        return f"it was made for another config: {', '.join(_differing_keys(made, ours))} differ"
    return None


def _differing_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two configs as plain data."""
    out = []
    for key in sorted(set(a) | set(b), key=str):
        va, vb = a.get(key), b.get(key)
        name = f"{prefix}{key}"
        if isinstance(va, dict) and isinstance(vb, dict):
            out.extend(_differing_keys(va, vb, f"{name}."))
        elif va != vb:
            out.append(name)
    return out


def _register(stop, *paths) -> None:
    """Files a repeated signal removes when it ends the command at once."""
    register = getattr(stop, "remove_on_abort", None)
    if register is not None:
        register(*(p for p in paths if p is not None))


def extend(record: str | os.PathLike, overrides: list[str] | tuple[str, ...] = (),
           out: str | os.PathLike | None = None,
           progress: Callable[[int, int], None] | None = None,
           command: str | None = None, *, stop=None, resume: bool = False,
           limits: Limits | None = None) -> RunResult:
    """Continue the finished run ``record`` under its own config with ``overrides`` (only
    ``time.t_end`` and ``time.checkpoint_every`` may change), into ``out`` (default: the
    record itself, replaced atomically). Every earlier frame is kept.

    Only the record's attributes, static variables, ``bin_position`` and last frame are
    loaded; the other frames are checked readable a block at a time and copied as bytes.
    With ``time.checkpoint_every`` the extension is built in ``out.partial`` and
    checkpointed to ``out.checkpoint`` as a run is (:func:`simulate`), and ``resume``
    continues it from there. A record that is missing, unreadable or lacks what an
    extension needs raises :class:`sphlab.checkpoint.RecordError` naming it."""
    record = Path(record)
    out = Path(out) if out is not None else record
    ds = _open_record(record)
    try:
        cfg, old_cfg, recorded = _record_config(ds, record, overrides)
        _check_extension(old_cfg, cfg.to_dict())
        if not cfg.time.t_end > recorded["t_end"]:
            given = any(o.split("=", 1)[0].strip() == "time.t_end" for o in overrides)
            raise ConfigError("time.t_end", cfg.time.t_end,
                              f"a time after the record's t_end = {recorded['t_end']} s"
                              + ("" if given else ", given with --set time.t_end=T"))
        ckpt = sibling(out, checkpoint.CHECKPOINT_SUFFIX)
        partial = sibling(out, checkpoint.PARTIAL_SUFFIX)
        checkpoint.refuse_unresumed(ckpt, partial, out, resume)
        resumed = resume and os.path.lexists(ckpt)
        # a record written before the serial numbers existed is extended without them
        plan = make_plan(cfg, limits, output=out, serial="serial" in ds.variables,
                         held=_on_disk(partial) if resumed else 0.0)
        if plan.dt != recorded["dt"]:  # the record's config gives another dt than it holds
            raise checkpoint.RecordError(
                f"{str(record)!r}: its attribute 'dt' is {checkpoint._show(recorded['dt'])}; "
                f"expected {plan.dt!r} s, the time step its own config gives (the record "
                "is not as sphlab run wrote it)")
        n_frames = ds.dimensions["time"].size if "time" in ds.dimensions else 0
        origin = {"t_end": recorded["t_end"], "n_steps": int(recorded["n_steps"]),
                  "n_frames": int(n_frames)}
        keep = plan.checkpoint_every is not None
        state = None if resumed else checkpoint.state_from_record(ds, plan, repr(str(record)))
    finally:
        ds.close()
    if resumed:
        state = checkpoint.load(ckpt, plan, origin=origin)
        writer = _reopen_partial(out, partial, ckpt, state, stop, command, plan.cfg)
    else:
        if recorded["n_steps"] != state.step:  # what the extension's steps count from
            raise checkpoint.RecordError(
                f"{str(record)!r}: its attribute 'n_steps' is "
                f"{checkpoint._show(recorded['n_steps'])}; expected {state.step}, the step "
                "of its last frame and of its end state")
        problem = checkpoint.unreadable(record)
        if problem:
            raise checkpoint.RecordError(f"{str(record)!r} cannot be read in full "
                                         f"({problem}); expected a readable run record")
        if keep:
            tmp = str(partial)
        else:
            fd, tmp = tempfile.mkstemp(prefix=temp_prefix(out), suffix=".tmp", dir=out.parent)
            os.close(fd)
        _register(stop, tmp, ckpt if keep else None)
        try:
            shutil.copyfile(record, tmp)
            os.chmod(tmp, file_mode())
            with _critical(stop):
                writer = RunWriter.reopen(out, tmp, state.n_frames)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        attrs = run_attributes(plan, command)
        with _critical(stop):
            writer.set_attrs({k: attrs[k] for k in ("t_end", "n_steps", "config",
                                                    "energy_check")})
            writer.set_attrs({"history": f"{writer.ds.getncattr('history')}\n"
                              + attrs["history"].replace("created", "extended", 1)
                              + f" from step {state.step} ({provenance.summary(attrs)})"})
    saver = (_Saver(plan, writer, ckpt, stop, origin, step=state.step if resumed else None)
             if keep or resumed else None)
    return _drive(plan, writer, state, progress, stop, saver, resumed=resumed)


def _open_record(record: Path):
    """The run record to extend, open for reading (netCDF4), or RecordError saying why
    it cannot be."""
    import netCDF4

    where = repr(str(record))
    expected = "expected a finished sphlab run record (.nc)"
    try:
        st = os.stat(record)
    except FileNotFoundError:
        raise checkpoint.RecordError(f"{where}: no such file; {expected}") from None
    except OSError as exc:
        raise checkpoint.RecordError(f"{where}: cannot be opened ({exc.strerror}); "
                                     f"{expected}") from None
    if stat.S_ISDIR(st.st_mode):
        raise checkpoint.RecordError(f"{where} is a directory; {expected}")
    if not stat.S_ISREG(st.st_mode):
        raise checkpoint.RecordError(f"{where} is not a regular file; {expected}")
    if st.st_size == 0:
        raise checkpoint.RecordError(f"{where} is empty (0 bytes); {expected}")
    try:
        return netCDF4.Dataset(record, "r")
    except (OSError, RuntimeError, ValueError) as exc:
        raise checkpoint.RecordError(f"{where} is not a readable netCDF file ({exc}); "
                                     f"{expected}") from None


def _record_config(ds, record: Path, overrides) -> tuple[SimConfig, dict, dict]:
    """(config with ``overrides``, the record's own config as a mapping, its t_end, dt and
    n_steps) of the open record ``ds``; RecordError when the record garbles them."""
    import numpy as np
    import yaml

    from sphlab.load import _check_size, apply_override

    where = repr(str(record))
    try:
        attrs = {key: ds.getncattr(key) for key in ds.ncattrs()}
    except (OSError, RuntimeError, ValueError, UnicodeDecodeError) as exc:
        raise checkpoint.RecordError(f"{where}: its attributes cannot be read ({exc})") from None
    if "status" not in attrs:
        raise checkpoint.RecordError(f"{where} has no attribute 'status'; expected a record "
                                     "written by sphlab run")
    if attrs.get("status") != "ok":
        raise ConfigError("--extend", str(record), "a finished run with status ok (got "
                          f"status {checkpoint._show(attrs.get('status'))})")
    if "config" not in attrs:
        raise checkpoint.RecordError(f"{where} lacks the attribute 'config' (the run's "
                                     "config as YAML); expected a record written by sphlab run")
    text = attrs["config"]
    if not isinstance(text, str):
        raise checkpoint.RecordError(f"{where}: its attribute 'config' is "
                                     f"{checkpoint._show(text)}; expected the run's config "
                                     "as YAML text")
    try:
        old = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise checkpoint.RecordError(f"{where}: its attribute 'config' is not valid YAML "
                                     f"({' '.join(str(exc).split())[:200]})") from None
    if not isinstance(old, dict):
        raise checkpoint.RecordError(f"{where}: its attribute 'config' is "
                                     f"{checkpoint._show(old)}; expected a YAML mapping")
    try:
        _check_size(old, "config")
        old = json.loads(json.dumps(old))
        config_from_dict(json.loads(json.dumps(old)))
    except (ConfigError, TypeError, ValueError) as exc:
        raise checkpoint.RecordError(f"{where}: its attribute 'config' is not a valid "
                                     f"config ({exc})") from None
    recorded = {}
    for key in ("t_end", "dt", "n_steps"):
        value = np.atleast_1d(attrs.get(key))
        if (key not in attrs or value.dtype.kind not in "iuf" or value.size != 1
                or not np.isfinite(value[0])):
            raise checkpoint.RecordError(f"{where}: its attribute {key!r} is "
                                         f"{checkpoint._show(attrs.get(key))}; expected a "
                                         "number")
        recorded[key] = value[0].item()
    recorded["t_end"], recorded["dt"] = float(recorded["t_end"]), float(recorded["dt"])
    data = json.loads(json.dumps(old))
    for item in overrides:
        apply_override(data, item)
    return config_from_dict(data), old, recorded


def _check_extension(old: dict, new: dict) -> None:
    allowed = {("time", "t_end"), ("time", "checkpoint_every")}
    for section, value in new.items():
        before = old.get(section)
        if isinstance(value, dict) and isinstance(before, dict):
            for key, v in value.items():
                if (section, key) not in allowed and before.get(key) != v:
                    raise ConfigError(f"{section}.{key}", v, f"the record's value "
                                      f"{before.get(key)!r} (only time.t_end may change "
                                      "when extending)")
        elif before != value:
            raise ConfigError(section, value, "the record's value (only time.t_end may "
                              "change when extending)")


def _drive(plan: RunPlan, writer: RunWriter, state: RunState, progress, stop,
           save_checkpoint: _Saver | None, resumed: bool = False) -> RunResult:
    """Run the loop into ``writer`` and finish the record (or keep/discard it when stopped
    or failed).

    A stopped run keeps its partial record and a fresh checkpoint after SIGTERM or
    SIGHUP, and after any signal when it was itself resumed from a checkpoint (the work of
    the earlier invocations is never thrown away by a Ctrl-C). A run that fails with an
    error once a checkpoint of it is on disk keeps that checkpoint and the partial record
    (the frames after it are written again on resume): an error of the environment
    (:data:`_ENVIRONMENT_ERRORS`) is raised as :class:`Failed`, any other error as itself,
    with a note naming what is kept. A KeyboardInterrupt raised through the API (no stop
    flag installed) keeps a resumed run's files too."""
    ckpt = save_checkpoint.ckpt if save_checkpoint is not None else None
    try:
        result = run(plan, _GuardedSink(writer, stop), state=state, progress=progress,
                     stop=stop, checkpoint=save_checkpoint)
        if result.status == "stopped":
            signum = getattr(stop, "signum", 0)
            if ckpt is not None and (signum in _KEEP_ON or resumed):
                with _critical(stop):
                    save_checkpoint(state, result.wall_seconds - state.wall_seconds)
                    writer.suspend()
                raise Stopped(signum, ckpt)
            raise Stopped(signum, None, save_checkpoint.step if ckpt is not None else None)
        with _critical(stop):
            writer.write_end_state(*checkpoint.end_state_attrs(
                state, result.wall_seconds - state.wall_seconds))
            writer.set_attrs({
                "status": result.status,
                "unstable_step": result.step if result.status != "ok" else -1,
                "unstable_reason": result.reason,
                "max_neighbors": result.max_neighbors,
                "source_emitted": sum(src.n_emitted for src in state.sources),
                "source_skipped": sum(src.n_skipped for src in state.sources),
                "wall_seconds": round(result.wall_seconds, 3),
            })
            writer.close()
    except BaseException as exc:
        if isinstance(exc, Stopped) and exc.checkpoint is not None:
            raise
        error = isinstance(exc, Exception) and not isinstance(exc, Stopped)
        saved = save_checkpoint.step if save_checkpoint is not None else None
        # an error once a checkpoint of this run is on disk, or a Ctrl-C raised through
        # the API (no stop flag) in a resumed run: the work is kept, as a flag's stop does
        if (ckpt is not None and os.path.lexists(ckpt)
                and ((error and saved is not None) or (not isinstance(exc, Exception)
                                                       and resumed))):
            with _cleanup(stop):
                writer.release()
            if error and isinstance(exc, _ENVIRONMENT_ERRORS):
                raise Failed(exc, ckpt, writer.tmp, saved) from exc
            if error:
                exc.add_note(f"sphlab: the checkpoint of step {saved} is kept in {ckpt} with "
                             f"the partial record {writer.tmp} (--resume continues)")
            raise
        with _cleanup(stop):
            writer.abort()
            if ckpt is not None:
                ckpt.unlink(missing_ok=True)
        raise
    if ckpt is not None:
        ckpt.unlink(missing_ok=True)
    return result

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
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from sphlab import __version__, checkpoint, provenance
from sphlab.config import SimConfig
from sphlab.io import RunWriter, file_mode, open_run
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
        "configuration (seed Eq. 2); frame n+1 follows from frame n by the seed's "
        "Eq. 1-8 applied save_every times.",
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
    """A run stopped by a signal; ``checkpoint`` is the restart file kept, or None."""

    def __init__(self, signum: int, checkpoint: Path | None):
        super().__init__(f"stopped by signal {signum}")
        self.signum = signum
        self.checkpoint = checkpoint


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
    and the signal was SIGTERM or SIGHUP. ``resume`` continues from that checkpoint when
    there is one (and starts afresh when there is none). ``limits`` bound the work
    (:class:`sphlab.limits.Limits`; the defaults when None).
    """
    path = Path(path)
    plan = make_plan(cfg, limits, output=path)
    ckpt = sibling(path, checkpoint.CHECKPOINT_SUFFIX)
    partial = sibling(path, checkpoint.PARTIAL_SUFFIX)
    keep = plan.checkpoint_every is not None
    if resume and ckpt.exists():
        state = checkpoint.load(ckpt, plan)
        if not partial.exists():
            raise checkpoint.CheckpointError(f"{ckpt}: its partial record {partial} is gone")
        with _critical(stop):
            try:
                writer = RunWriter.reopen(path, partial, state.n_frames)
                _register(stop, writer.tmp, ckpt)
            except (OSError, RuntimeError, ValueError, KeyError) as exc:
                raise checkpoint.CheckpointError(
                    f"{partial}: the partial record does not open ({exc}); remove it and "
                    f"{ckpt.name} to start afresh") from None
            now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
            writer.set_attrs({"history": f"{writer.ds.getncattr('history')}\n{now} resumed "
                              f"at step {state.step} by {command or ' '.join(sys.argv)}"})
    else:
        state = initial_state(plan)
        with _critical(stop):
            writer = RunWriter(path, plan.particles, run_attributes(
                plan, command or " ".join(sys.argv)), partial=partial if keep else None)
            _register(stop, writer.tmp, ckpt if keep else None)

    def save_checkpoint(s: RunState, elapsed: float) -> None:
        with _critical(stop):
            writer.sync()
            checkpoint.save(ckpt, plan, s, elapsed)

    return _drive(plan, writer, state, progress, stop, save_checkpoint if keep else None,
                  ckpt if keep else None)


def _register(stop, *paths) -> None:
    """Files a repeated signal removes when it ends the command at once."""
    register = getattr(stop, "remove_on_abort", None)
    if register is not None:
        register(*(p for p in paths if p is not None))


def extend(record: str | os.PathLike, overrides: list[str] | tuple[str, ...] = (),
           out: str | os.PathLike | None = None,
           progress: Callable[[int, int], None] | None = None,
           command: str | None = None, *, stop=None,
           limits: Limits | None = None) -> RunResult:
    """Continue the finished run ``record`` under its own config with ``overrides`` (only
    ``time.t_end`` and ``time.checkpoint_every`` may change), into ``out`` (default: the
    record itself, replaced atomically). Every earlier frame is kept."""
    import yaml

    from sphlab.load import apply_override

    record = Path(record)
    with open_run(record) as ds:
        if ds.attrs.get("status") != "ok":
            raise ConfigError("--extend", str(record), "a finished run with status ok (got "
                              f"status {ds.attrs.get('status')!r})")
        old = yaml.safe_load(ds.attrs["config"])
        data = json.loads(json.dumps(old))
        for item in overrides:
            apply_override(data, item)
        cfg = config_from_dict(data)
        _check_extension(old, cfg.to_dict())
        if not cfg.time.t_end > float(ds.attrs["t_end"]):
            raise ConfigError("time.t_end", cfg.time.t_end,
                              f"a time after the record's t_end = {ds.attrs['t_end']} s")
        plan = make_plan(cfg, limits, output=out if out is not None else record)
        if plan.dt != float(ds.attrs["dt"]):
            raise ConfigError("time.t_end", cfg.time.t_end, "the record's dt")
        state = checkpoint.state_from_record(ds.load(), plan)
        state.step = int(ds.attrs["n_steps"])
    out = Path(out) if out is not None else record
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(out), suffix=".tmp", dir=out.parent)
    os.close(fd)
    _register(stop, tmp)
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
        writer.set_attrs({k: attrs[k] for k in ("t_end", "n_steps", "config", "energy_check")})
        writer.set_attrs({"history": f"{writer.ds.getncattr('history')}\n"
                          + attrs["history"].replace("created", "extended")})
    return _drive(plan, writer, state, progress, stop, None, None)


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
           save_checkpoint, ckpt: Path | None) -> RunResult:
    """Run the loop into ``writer`` and finish the record (or keep/discard it when stopped)."""
    try:
        result = run(plan, _GuardedSink(writer, stop), state=state, progress=progress,
                     stop=stop, checkpoint=save_checkpoint)
        if result.status == "stopped":
            signum = getattr(stop, "signum", 0)
            if ckpt is not None and signum in _KEEP_ON:
                with _critical(stop):
                    save_checkpoint(state, result.wall_seconds - state.wall_seconds)
                    writer.suspend()
                raise Stopped(signum, ckpt)
            raise Stopped(signum, None)
        with _critical(stop):
            writer.write_end_state(*checkpoint.end_state_attrs(state))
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
        if not (isinstance(exc, Stopped) and exc.checkpoint is not None):
            with _cleanup(stop):
                writer.abort()
                if ckpt is not None:
                    ckpt.unlink(missing_ok=True)
        raise
    if ckpt is not None:
        ckpt.unlink(missing_ok=True)
    return result

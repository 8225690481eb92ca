"""Particles sharing a slot are told apart: a run with sources numbers its particles
(``serial``), so that a particle that left at an open side and the one emitted into its
slot later are not one trajectory (in the record, nor in ParaView)."""

import netCDF4
import numpy as np
import pytest
from support import StopAt
from test_checkpoint import _assert_same_frames, _cfg

from sphlab.checkpoint import CheckpointError, sibling
from sphlab.io import RunWriter
from sphlab.runner import Stopped, simulate


def _tunnel(extra=()):
    return _cfg("tunnel", ["time.t_end=0.6", "time.save_every=2", *extra])


def _read(path):
    with netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        return ({v: ds[v][:] for v in ("serial", "active", "x", "y", "u")},
                {k: ds.getncattr(k) for k in ds.ncattrs()})


def test_each_particle_has_one_serial_and_a_refilled_slot_a_new_one(tmp_path):
    out = tmp_path / "t.nc"
    simulate(_tunnel(), out)
    f, attrs = _read(out)
    serial, active, x = f["serial"], f["active"], f["x"]
    n0, emitted = int(attrs["n_initial"]), int(attrs["source_emitted"])
    # frame 0: the initial particles carry their slot's number, empty slots -1
    assert np.array_equal(serial[:, 0], np.where(active[:, 0] == 1, np.arange(len(x)), -1))
    assert (serial[active == 0] == -1).all() and (serial[active == 1] >= 0).all()
    for k in range(serial.shape[1]):  # within a frame no two particles share a number
        s = serial[active[:, k] == 1, k]
        assert np.unique(s).size == s.size
    # every emitted particle got the next number: n0 .. n0 + emitted - 1 (those still in
    # the box when a frame was saved appear)
    new = np.unique(serial[serial >= n0])
    assert new.max() <= n0 + emitted - 1 and new.size > 0.9 * emitted
    # a slot that keeps its number keeps its particle: it moves less than |u| dt a step
    dt_frame = float(attrs["dt"]) * int(attrs["save_every"])
    both = (active[:, 1:] == 1) & (active[:, :-1] == 1)
    same = both & (serial[:, 1:] == serial[:, :-1])
    step = np.abs(x[:, 1:] - x[:, :-1])
    assert (step[same] <= 2 * np.nanmax(np.abs(f["u"])) * dt_frame).all()
    refilled = both & (serial[:, 1:] != serial[:, :-1])
    assert refilled.sum() > 0  # the run refills slots between two saved frames
    assert (serial[:, 1:][refilled] > serial[:, :-1][refilled]).all()  # a later particle
    # the slots the reviewer found: outlet to inlet under one id, now two particles
    jumps = both & (step > 0.5)
    assert jumps.sum() > 0 and not (jumps & same).any()


def test_a_closed_run_has_no_serial_numbers(tmp_path):
    out = tmp_path / "d.nc"
    simulate(_cfg("dam_break", ["time.t_end=0.02"]), out)
    with netCDF4.Dataset(out) as ds:
        assert "serial" not in ds.variables


def test_serial_numbers_survive_a_resume_and_refuse_a_mismatch(tmp_path):
    full, out = tmp_path / "full.nc", tmp_path / "run.nc"
    simulate(_tunnel(), full)
    cfg = _tunnel(["time.checkpoint_every=3600"])
    with pytest.raises(Stopped):
        simulate(cfg, out, stop=StopAt(150))
    simulate(cfg, out, resume=True)
    _assert_same_frames(full, out)  # serial included
    # a partial record whose serial numbers do not match its checkpoint is refused
    with pytest.raises(Stopped):
        simulate(cfg, out, stop=StopAt(40))
    partial = sibling(out, ".partial")
    with netCDF4.Dataset(partial, "a") as ds:
        ds.renameVariable("serial", "serial_old")
    with pytest.raises(CheckpointError, match="serial numbers"):
        simulate(cfg, out, resume=True)
    assert partial.exists() and sibling(out, ".checkpoint").exists()  # the work is kept


def test_writer_refuses_serial_numbers_it_does_not_hold(tmp_path):
    from sphlab.particles import Particles

    p = Particles.create([0.1, 0.2], [0.1, 0.2])
    with RunWriter(tmp_path / "a.nc", p, {}) as w:
        with pytest.raises(ValueError, match="serial"):
            w.write_frame(0, 0.0, p, serial=np.arange(2))
    with RunWriter(tmp_path / "b.nc", p, {}, serial=True) as w:
        with pytest.raises(ValueError, match="serial"):
            w.write_frame(0, 0.0, p)
        w.write_frame(0, 0.0, p, serial=np.array([7, 9]))
        w.close()
    with netCDF4.Dataset(tmp_path / "b.nc") as ds:
        assert ds["serial"][:, 0].tolist() == [7, 9]


def test_export_carries_the_serial_numbers(tmp_path):
    import meshio

    from sphlab.export import export_vtk

    out = tmp_path / "t.nc"
    simulate(_tunnel(["time.t_end=0.2", "time.save_every=20"]), out)
    pvd = export_vtk(out, tmp_path / "vtk")
    files = sorted(pvd.parent.glob("*.vtu"))
    f, _ = _read(out)
    assert len(files) == f["serial"].shape[1]
    for k, path in enumerate(files):
        mesh = meshio.read(path)
        assert np.array_equal(mesh.point_data["serial"], f["serial"][:, k])


def test_an_old_record_without_serial_numbers_is_sized_without_them(tmp_path):
    """An extension of a source run's record written before the serial numbers existed
    writes none, and the record-size limit counts none: a limit between the sizes with
    and without them lets the old record extend and refuses the new one."""
    from sphlab.limits import Limits, output_bytes
    from sphlab.plan import make_plan
    from sphlab.runner import extend
    from sphlab.spec import ConfigError

    new, old = tmp_path / "new.nc", tmp_path / "old.nc"
    simulate(_tunnel(["time.t_end=0.2"]), new)
    simulate(_tunnel(["time.t_end=0.2"]), old)
    with netCDF4.Dataset(old, "a") as ds:
        ds.renameVariable("serial", "serial_old")  # as an older sphlab wrote it
    longer = make_plan(_tunnel(["time.t_end=0.4"]))
    without, with_serial = (output_bytes(longer.n_steps, longer.save_every,
                                         longer.n_capacity, s) for s in (False, True))
    assert without < with_serial
    limits = Limits(max_output=(without + with_serial) / 2, check_disk=False)
    extend(old, ["time.t_end=0.4"], limits=limits)
    with netCDF4.Dataset(old) as ds:
        assert "serial" not in ds.variables and ds.dimensions["time"].size > 0
    with pytest.raises(ConfigError, match="time.save_every"):
        extend(new, ["time.t_end=0.4"], limits=limits)

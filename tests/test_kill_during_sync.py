"""A SIGKILL while RunWriter.sync() flushes leaves the partial record readable up to the
frames of the sync before (what the checkpoint on disk counts, and --resume reads).

With the time series compressed, each flush rewrote their growing last chunk elsewhere
and a kill inside it left the index pointing at space already reused: "NetCDF: HDF error
(variable 'time')" for good (found by SIGKILLs of runs, 3 of 15 left so)."""

import os
import signal
import time

import numpy as np
import pytest

from sphlab import checkpoint
from sphlab.io import RunWriter


class _Frame:
    def __init__(self, n, rng):
        self.n = n
        for k in ("x", "y", "u", "v", "rho", "mass", "rho0"):
            setattr(self, k, rng.random(n))
        self.fluid, self.fixed = np.zeros(n, np.int32), np.zeros(n, np.int8)
        self.active = np.ones(n, np.int8)

    def __len__(self):
        return self.n


def _writer(path, w, frames_per_sync):
    """The child: frames, a sync, frames, ...; says 'S<n>' before each sync (n: frames of
    the sync before, the count a checkpoint would hold) and 'E' after it."""
    rng = np.random.default_rng(0)
    p = _Frame(2000, rng)
    wr = RunWriter(path, p, {"title": "t"}, partial=str(path) + ".partial")
    synced = 0
    for i in range(100000):
        for k in ("x", "y", "u", "v", "rho"):
            getattr(p, k)[:] = rng.random(p.n)
        wr.write_frame(i, 0.01 * i, p)
        if wr.n_frames % frames_per_sync == 0:
            os.write(w, f"S{synced}\n".encode())
            wr.sync()
            synced = wr.n_frames
            os.write(w, b"E\n")


@pytest.mark.parametrize("trial", range(6))
def test_sigkill_during_sync_leaves_the_synced_frames_readable(tmp_path, trial):
    r, w = os.pipe()
    out = tmp_path / "run.nc"
    pid = os.fork()
    if pid == 0:
        try:
            os.close(r)
            _writer(out, w, 300)
        finally:
            os._exit(0)
    os.close(w)
    lines = os.fdopen(r)
    starts = []
    last_synced = None
    for line in lines:  # time the first two syncs, then kill inside the third
        if line.startswith("S"):
            t0, last_synced = time.perf_counter(), int(line[1:])
            if len(starts) == 2:
                time.sleep(np.random.default_rng(trial).uniform(0.1, 0.9) * min(starts))
                os.kill(pid, signal.SIGKILL)
                break
        elif line.startswith("E"):
            starts.append(time.perf_counter() - t0)
    os.waitpid(pid, 0)
    lines.close()
    assert len(starts) == 2 and last_synced == 600  # killed inside the third sync
    assert checkpoint.unreadable(str(out) + ".partial", last_synced) == ""

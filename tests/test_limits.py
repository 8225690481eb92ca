"""The memory a run may use is the machine's or, lower, its cgroup's (a SLURM job's --mem,
a container's): read from cgroup v1 and v2 trees, every ancestor's limit counting. The
disk a record may use: the free space, then a reservation (fallocate) that a quota or a
file-size limit refuses."""

import errno
import math
import os
from pathlib import Path

import pytest

from sphlab import limits

ROOT = Path(__file__).resolve().parents[1]


def _tree(tmp_path, proc_lines, files):
    tmp_path.mkdir(parents=True, exist_ok=True)
    proc = tmp_path / "cgroup"
    proc.write_text("\n".join(proc_lines) + "\n")
    for rel, text in files.items():
        f = tmp_path / "sys" / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return str(proc), str(tmp_path / "sys")


def test_cgroup_v2_limit_of_the_job_or_an_ancestor(tmp_path):
    proc, root = _tree(tmp_path, ["0::/slurm/uid_1/job_7/step_0"], {
        "slurm/uid_1/job_7/step_0/memory.max": "max\n",
        "slurm/uid_1/job_7/memory.max": "1048576000\n",  # --mem 1000M
        "slurm/memory.max": "68719476736\n"})
    assert limits.cgroup_memory_limit(proc, root) == 1048576000


def test_cgroup_v1_limit_and_no_limit(tmp_path):
    proc, root = _tree(tmp_path, ["4:memory:/job_7", "3:cpuset:/"], {
        "memory/job_7/memory.limit_in_bytes": "2147483648\n",
        "memory/memory.limit_in_bytes": "9223372036854771712\n"})  # v1's 'unlimited'
    assert limits.cgroup_memory_limit(proc, root) == 2147483648
    proc, root = _tree(tmp_path / "b", ["4:memory:/", "0::/"], {
        "memory/memory.limit_in_bytes": "9223372036854771712\n", "memory.max": "max\n"})
    assert limits.cgroup_memory_limit(proc, root) == math.inf
    assert limits.cgroup_memory_limit(str(tmp_path / "missing"), root) == math.inf


def test_the_default_memory_limit_follows_the_cgroup(monkeypatch):
    monkeypatch.setattr(limits, "physical_memory", lambda: 100e9)
    monkeypatch.setattr(limits, "cgroup_memory_limit", lambda: 1e9)
    assert limits.default_max_memory() == 1e9 == limits.Limits().max_memory
    monkeypatch.setattr(limits, "cgroup_memory_limit", lambda: math.inf)
    assert limits.default_max_memory() == 80e9 == limits.Limits().max_memory


def test_a_run_fits_the_memory_the_workflow_asks_for_it():
    """Inside a SLURM job whose --mem is the workflow's request for the run (study's
    rounding of the run's estimate; SLURM counts MiB), the run's own memory check
    passes."""
    from sphlab import study

    for n in (1_000, 40_000, 2_000_000):
        need = limits.memory_need(n, 4 * n)
        mem_mb = study._job_mb(need, study.MIN_JOB_MB)
        limits.Limits(max_memory=mem_mb * 2**20).check_run(
            n_steps=10, n_capacity=n, n_bins=4 * n, save_every=1, steps_key="time.t_end",
            steps_value=1.0)


def _can_reserve(directory) -> bool:
    fd = limits._unnamed_file(str(directory))
    if fd < 0:
        return False
    try:
        return limits._fallocate(fd, 4096) == 0
    finally:
        os.close(fd)


def test_a_reservation_is_given_and_freed_leaving_no_file(tmp_path):
    if not _can_reserve(tmp_path):
        pytest.skip("this file system cannot reserve (no fallocate)")
    assert limits.reserve(tmp_path, 64e6) == ""
    assert list(tmp_path.iterdir()) == []


def test_a_reservation_beyond_the_disk_is_refused(tmp_path):
    """The file system itself says no (ext4 here: no space, or a file too large)."""
    import shutil

    if not _can_reserve(tmp_path) or limits.filesystem_type(tmp_path) == "tmpfs":
        pytest.skip("this file system cannot reserve (no fallocate, or in memory)")
    said = limits.reserve(tmp_path, 2 * shutil.disk_usage(tmp_path).total)
    assert said in (limits.RESERVE_REFUSALS[errno.ENOSPC],
                    limits.RESERVE_REFUSALS[errno.EFBIG])
    assert list(tmp_path.iterdir()) == []


def test_a_run_over_its_disk_quota_is_refused_naming_the_key(tmp_path, monkeypatch, capsys):
    """A quota the free space does not show (the reservation fails with EDQUOT, as a
    quota'd file system answers): exit 2 before anything is written, naming
    time.save_every and the quota."""
    from pathlib import Path

    from sphlab.cli import main

    asked = []

    def quota(fd, nbytes):
        asked.append(nbytes)
        return errno.EDQUOT

    monkeypatch.setattr(limits, "_fallocate", quota)
    monkeypatch.setattr(limits, "filesystem_type", lambda d: "ext4")  # tmp_path may be tmpfs
    config = str(Path(__file__).resolve().parents[1] / "config" / "scenarios" / "dam_break.yaml")
    out = tmp_path / "new" / "run.nc"
    code = main(["run", config, "-o", str(out), "--quiet", "--set", "particles.n_particles=200",
                 "--set", "time.t_end=0.02"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "time.save_every" in err and "Disk quota exceeded" in err and str(out) in err
    assert list(tmp_path.iterdir()) == []  # not even the directory
    from sphlab.load import load_config
    from sphlab.plan import run_size

    size = run_size(load_config(config, ["particles.n_particles=200", "time.t_end=0.02"]))
    assert asked == [int(size.record_bytes)]  # the record's own estimate was reserved
    monkeypatch.setattr(limits, "_fallocate", lambda fd, n: errno.EOPNOTSUPP)
    assert main(["run", config, "-o", str(out), "--quiet", "--set",  # cannot reserve: runs
                 "particles.n_particles=200", "--set", "time.t_end=0.02"]) == 0


def test_the_dag_time_check_reserves_nothing(monkeypatch):
    """The study's check at `snakemake -n` (study.plan_size) leaves the disk to the run,
    on the machine it runs on."""
    from sphlab import study
    from sphlab.load import load_config

    def never(fd, nbytes):
        raise AssertionError("reserved at DAG time")

    monkeypatch.setattr(limits, "_fallocate", never)
    cfg = load_config(str(ROOT / "config" / "scenarios" / "dam_break.yaml"),
                      ["particles.n_particles=300"])
    assert study.plan_size("s", "p", cfg).n_capacity > 0


def test_memory_file_systems_are_not_reserved_on(tmp_path, monkeypatch):
    """On tmpfs the reserved pages would be memory (of the job's cgroup): only the free
    space is checked there."""
    def never(fd, nbytes):
        raise AssertionError("reserved on tmpfs")

    monkeypatch.setattr(limits, "_fallocate", never)
    monkeypatch.setattr(limits, "filesystem_type", lambda d: "tmpfs")
    assert limits.reserve(tmp_path, 1e9) == ""


def test_the_file_system_type_is_that_of_the_deepest_mount(tmp_path):
    mounts = tmp_path / "mounts"
    mounts.write_text("/dev/vda / ext4 rw 0 0\n"
                      "tmpfs /tmp tmpfs rw 0 0\n"
                      "srv:/home /home/my\\040files nfs4 rw 0 0\n"
                      "tmpfs /tmpx tmpfs rw 0 0\n")
    assert limits.filesystem_type("/tmp/a/b", str(mounts)) == "tmpfs"
    assert limits.filesystem_type("/tmp", str(mounts)) == "tmpfs"
    assert limits.filesystem_type("/tm", str(mounts)) == "ext4"
    assert limits.filesystem_type("/home/my files/run", str(mounts)) == "nfs4"
    assert limits.filesystem_type("/home/my", str(mounts)) == "ext4"
    assert limits.filesystem_type("/x", str(tmp_path / "missing")) == ""


def test_a_resume_reserves_only_what_its_partial_record_lacks(monkeypatch, tmp_path):
    asked = []
    monkeypatch.setattr(limits, "_fallocate", lambda fd, n: asked.append(n) or 0)
    monkeypatch.setattr(limits, "filesystem_type", lambda d: "ext4")
    run = {"n_steps": 1000, "n_capacity": 10_000, "n_bins": 100, "save_every": 1,
           "steps_key": "time.t_end", "steps_value": 1.0, "output": str(tmp_path / "r.nc")}
    size = limits.output_bytes(1000, 1, 10_000)
    limits.Limits().check_run(**run)
    limits.Limits().check_run(**run, held=0.25 * size)
    assert asked == [int(size), int(0.75 * size)]


def test_the_memory_of_wide_kernels_counts_their_neighbour_lists(tmp_path, capsys):
    """h = 40 spacings: about 5,000 neighbours a particle, whose lists (16 bytes an entry
    beyond the 5.3 of h = 1.3 spacings) are most of the memory: refused before the state
    exists, naming particles.h_factor; at h = 1.3 spacings nothing is added."""
    from sphlab.cli import main

    assert limits.memory_need(1000, 10, math.pi * 1.3**2) == limits.memory_need(1000, 10)
    k = math.pi * 40**2
    assert limits.memory_need(10**5, 0, k) == pytest.approx(
        limits.memory_need(10**5, 0) + 16 * 10**5 * (k - math.pi * 1.3**2))
    config = str(ROOT / "config" / "scenarios" / "dam_break.yaml")
    code = main(["run", config, "-o", str(tmp_path / "r.nc"), "--quiet", "--set",
                 "particles.n_particles=100000", "--set", "particles.h_factor=40",
                 "--max-memory-gb", "4"])
    err = capsys.readouterr().err
    assert code == 2 and "particles.h_factor: got 40" in err, err
    assert "neighbours each" in err and list(tmp_path.iterdir()) == []
    code = main(["run", config, "-o", str(tmp_path / "r.nc"), "--quiet", "--set",
                 "particles.n_particles=3000000", "--max-memory-gb", "4"])
    assert code == 2 and "particles.n_particles" in capsys.readouterr().err  # as before


def test_a_file_system_of_no_size_is_not_called_full(monkeypatch, tmp_path):
    """/sys and /proc report 0 bytes in all: a run's output there was refused as 'a
    record that fits on the disk ... 0 GB free', naming time.save_every; whether a file
    can be made there is the output check's to say."""
    import shutil
    from collections import namedtuple

    from sphlab import limits as L

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(0, 0, 0))
    assert L._free_bytes(tmp_path / "run.nc") == float("inf")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 5, 5))
    assert L._free_bytes(tmp_path / "run.nc") == 5.0

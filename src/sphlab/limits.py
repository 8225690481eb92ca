"""Bounds on the work a run may ask for, checked before anything large is allocated.

A config can ask for effectively endless work (``time.t_end = 1e12``), a memory bomb
(``particles.n_particles = 1e20``) or a disk bomb (millions of frames). :class:`Limits`
holds the bounds; :mod:`sphlab.plan` checks the particle count before it builds the
initial state, then the step count, memory and output size once they are known. Each
refusal is a ConfigError naming the key that made the run large, the estimate and how to
raise the limit (``sphlab run --max-steps / --max-memory-gb / --max-output-gb``).

A record must also fit where it goes: the file system's free space (statvfs), and then
what this user may still write there, by reserving the record's size for a moment in
an unnamed file beside it (:func:`reserve`, Linux ``fallocate``). The reservation sees
what free space does not: disk quotas (of the user, group or project) and the
largest file the file system allows. Where a file system cannot reserve (``fallocate``
unsupported, as on some NFS) and on file systems in memory (tmpfs, whose reserved pages
would be memory), only the free space is checked. Both use the uncompressed size, an
upper bound of the (compressed) record's.

The estimates are measured on this code (peak resident memory of ``sphlab run``: about
230 MB of interpreter, numba and libraries plus 1.4 kB per particle at N = 100k-400k; a
record stores 41 bytes per particle and frame, uncompressed, 49 with the serial numbers
of a run with sources).
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from sphlab.spec import ConfigError

BASE_MEMORY = 250e6  # bytes: interpreter, numba, numpy, netCDF
BYTES_PER_PARTICLE = 1500.0  # particle arrays, search buffers, scratch, frame copy
BYTES_PER_BIN = 8.0  # the sort's bin starts (int64) when the particles reach every bin
# neighbour lists beyond those of h = 1.3 spacings (pi 1.3^2 = 5.3 a particle, inside
# BYTES_PER_PARTICLE): 16 bytes an entry (measured 8.4-13 at N = 40k, h = 4-32 spacings)
NEIGHBOURS_COVERED = math.pi * 1.3**2
BYTES_PER_NEIGHBOUR = 16.0
RECORD_BYTES_PER_PARTICLE_FRAME = 41.0  # x, y, u, v, rho (f8) + active (i1)
RECORD_BYTES_PER_SERIAL = 8.0  # serial (i8) per particle and frame, in a run with sources
# mass, rho0 (f8), fluid (i4), fixed (i1), bin_position (i8), the particle coordinate (i4)
RECORD_BYTES_PER_PARTICLE = 33.0
RECORD_BYTES_PER_FRAME = 56.0  # time, step, g_x, g_y, n_active, mass_in, mass_out (8 B)
RECORD_BYTES_FIXED = 64e3  # attributes and headroom


def physical_memory() -> float:
    """Bytes of RAM of this machine (inf where the OS does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def default_max_memory() -> float:
    """The memory a run is allowed by default: 80 % of the machine's RAM (the rest for
    the system), or its cgroup's limit where that is lower (:func:`cgroup_memory_limit`:
    a SLURM job's --mem, which the workflow asks from the same estimate, or a
    container's)."""
    return min(0.8 * physical_memory(), cgroup_memory_limit())


_UNLIMITED = 2.0**60  # cgroup v1 writes 'no limit' as a number near 2**63


def cgroup_memory_limit(proc_cgroup: str = "/proc/self/cgroup",
                        root: str = "/sys/fs/cgroup") -> float:
    """The lowest memory limit (bytes) of this process's cgroup and its ancestors: v2
    ``memory.max``, v1 ``memory.limit_in_bytes``; inf when there is none or it cannot be
    read. A batch system that confines a job's memory (SLURM's task/cgroup) sets it."""
    try:
        with open(proc_cgroup, encoding="ascii", errors="replace") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return math.inf
    found = []
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        hierarchy, controllers, path = parts
        if hierarchy == "0" and controllers == "":
            base, name = Path(root), "memory.max"  # cgroup v2 (unified)
        elif "memory" in controllers.split(","):
            base, name = Path(root) / "memory", "memory.limit_in_bytes"  # v1
        else:
            continue
        here = base / path.lstrip("/")
        while True:  # every ancestor's limit applies too
            try:
                text = (here / name).read_text().strip()
            except OSError:
                text = ""
            if text.isdigit() and float(text) < _UNLIMITED:
                found.append(float(text))
            if here == base or base not in here.parents:
                break
            here = here.parent
    return min(found, default=math.inf)


#: how a refusal tells the user to raise each limit: sphlab run's flags, or the study's keys
RUN_FLAGS = {"max_steps": "--max-steps", "max_memory_gb": "--max-memory-gb",
             "max_output_gb": "--max-output-gb"}
STUDY_KEYS = {name: f"run_limits.{name} in the study config" for name in RUN_FLAGS}


@dataclass(frozen=True)
class Limits:
    """Upper bounds for one run. The defaults: 1e7 steps, 80 % of this machine's RAM or
    the cgroup's limit where lower (:func:`default_max_memory`), a record of 50 GB; a
    record must also fit the free disk space and be reservable there (:func:`reserve`).
    ``raise_with`` names, in the refusals, how each limit is raised (:data:`RUN_FLAGS`
    for `sphlab run`, :data:`STUDY_KEYS` for a study)."""

    max_steps: int = 10_000_000
    max_memory: float = field(default_factory=default_max_memory)
    max_output: float = 50e9
    check_disk: bool = True
    raise_with: tuple = tuple(RUN_FLAGS.items())

    def _how(self, name: str) -> str:
        return dict(self.raise_with)[name]

    def check_particles(self, n: float, key: str, value=None, what: str = "") -> None:
        """Refuse a particle count whose memory alone would pass ``max_memory``; the
        message names ``key`` with its ``value`` (default: n) and says what n is
        (``what``, default "n particles")."""
        need = memory_need(n, 0)
        if not need <= self.max_memory:
            raise ConfigError(key, n if value is None else value,
                              f"a run that fits in memory: about {_gb(need)} for "
                              f"{what or f'{n:.3g} particles'}, above the limit "
                              f"{_gb(self.max_memory)} "
                              f"(raise it with {self._how('max_memory_gb')})")

    def check_steps(self, n_steps: float, steps_key: str, steps_value,
                    dt_origin: str = "") -> None:
        """Refuse a run of more than ``max_steps`` steps (``n_steps`` may be the exact
        t_end / dt, beyond what an integer step count holds)."""
        if n_steps > self.max_steps:
            raise ConfigError(steps_key, steps_value,
                              f"a run of at most {self.max_steps:,} steps (this one needs "
                              f"{n_steps:.4g}, with dt from {dt_origin}; raise the limit "
                              f"with {self._how('max_steps')})")

    def check_run(self, *, n_steps: int, n_capacity: int, n_bins: int, save_every: int,
                  steps_key: str, steps_value, dt_origin: str = "",
                  output: str | os.PathLike | None = None, serial: bool = False,
                  held: float = 0.0, neighbours: float = 0.0, h_key: str = "particles.h",
                  h_value=None) -> None:
        """Refuse too many steps, too much memory or too large a record. ``held``: bytes
        the record already holds on the disk where it goes (the partial record a resume
        continues), not asked for again. ``neighbours``: the neighbours a particle has,
        about pi (h / spacing)^2; when their lists are most of the memory, the refusal
        names ``h_key`` (and ``h_value``) instead of the particle count."""
        self.check_steps(n_steps, steps_key, steps_value, dt_origin)
        need = memory_need(n_capacity, n_bins, neighbours)
        if need > self.max_memory:
            lists = need - memory_need(n_capacity, n_bins)
            key, value = ((h_key, h_value) if lists > 0.5 * need
                          else ("particles.n_particles", n_capacity))
            also = (f", {neighbours:.3g} neighbours each" if lists > 0 else "")
            raise ConfigError(key, value,
                              f"a run that fits in memory: about {_gb(need)} for "
                              f"{n_capacity} particles{also} and {n_bins} bins, above the "
                              f"limit {_gb(self.max_memory)} (raise it with "
                              f"{self._how('max_memory_gb')})")
        size = output_bytes(n_steps, save_every, n_capacity, serial)
        if size > self.max_output:
            raise ConfigError("time.save_every", save_every,
                              f"a record of at most {_gb(self.max_output)} (this one: about "
                              f"{_gb(size)} for {n_frames(n_steps, save_every):,} frames of "
                              f"{n_capacity} particles; save less often, or raise the limit "
                              f"with {self._how('max_output_gb')})")
        if output is not None and self.check_disk:
            free, more = _free_bytes(Path(output)), size - held
            if more > free:
                again = f", {_gb(held)} of it on disk already" if held else ""
                raise ConfigError("time.save_every", save_every,
                                  f"a record that fits on the disk: about {_gb(size)} "
                                  f"(uncompressed{again}), {_gb(free)} free where {output} "
                                  "goes")
            refused = reserve(_existing_dir(Path(output)), more)
            if refused:
                raise ConfigError("time.save_every", save_every,
                                  f"a record that can be written where {output} goes: "
                                  f"about {_gb(more)} more (uncompressed) could not be "
                                  f"reserved there ({refused})")


def memory_need(n_capacity: int, n_bins: int, neighbours: float = 0.0) -> float:
    """Bytes a run of ``n_capacity`` particle slots over ``n_bins`` bins, with about
    ``neighbours`` neighbours a particle, is allowed for (the estimate
    :meth:`Limits.check_run` compares with ``max_memory``; 1.5x the peak measured at
    N = 40k, 2.2x at 1M, with h = 1.3 spacings; the lists of more neighbours than that
    1.2-1.9x their peak at h = 4-32 spacings)."""
    lists = BYTES_PER_NEIGHBOUR * n_capacity * max(0.0, neighbours - NEIGHBOURS_COVERED)
    return BASE_MEMORY + BYTES_PER_PARTICLE * n_capacity + BYTES_PER_BIN * n_bins + lists


def n_frames(n_steps: int, save_every: int) -> int:
    """Frames a finished run saves: every save_every-th step and the last one."""
    return n_steps // save_every + 1 + (n_steps % save_every != 0)


def output_bytes(n_steps: int, save_every: int, n_capacity: int,
                 serial: bool = False) -> float:
    """Size of a finished record (bytes, before compression): its variables as loaded
    in memory, plus RECORD_BYTES_FIXED; ``serial``: the record numbers its particles (a
    run with sources)."""
    frames = n_frames(n_steps, save_every)
    per_frame = RECORD_BYTES_PER_PARTICLE_FRAME + (RECORD_BYTES_PER_SERIAL if serial else 0)
    return (per_frame * frames * n_capacity
            + RECORD_BYTES_PER_PARTICLE * n_capacity + RECORD_BYTES_PER_FRAME * frames
            + RECORD_BYTES_FIXED)


def _existing_dir(path: Path) -> Path:
    """The directory ``path`` goes in, or its nearest ancestor that exists."""
    probe = path.parent if str(path.parent) else Path(".")
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def _free_bytes(path: Path) -> float:
    """Bytes free where ``path`` goes; inf where that cannot be said: an unreadable file
    system, or one of no size (/sys, /proc: whether a file can be made there at all is
    the output check's to say, not the disk's)."""
    try:
        usage = shutil.disk_usage(_existing_dir(path))
    except OSError:
        return math.inf
    return float(usage.free) if usage.total > 0 else math.inf


#: what a failed reservation means, by errno (any other error: the check is not possible)
RESERVE_REFUSALS = {
    errno.EDQUOT: "a disk quota allows less: Disk quota exceeded",
    errno.ENOSPC: "the file system has less room than it reports free: No space left on "
                  "device",
    errno.EFBIG: "the file system allows no file this large: File too large",
}


def reserve(directory: str | os.PathLike, nbytes: float) -> str:
    """Reserve ``nbytes`` for a moment in an unnamed file in ``directory`` (O_TMPFILE;
    else a hidden file removed before anything is reserved) and free them: '' if the
    file system gave them, else why not (:data:`RESERVE_REFUSALS`). Also '' where the
    reservation cannot be tried (not Linux, no ``fallocate`` on this file system, no
    file can be made there): the free space is then all that is checked."""
    if not sys.platform.startswith("linux") or not 0 < nbytes < 2**63:
        return ""
    if filesystem_type(directory) in MEMORY_FILESYSTEMS:
        return ""  # its pages would be real memory; its free space is exact
    fd = _unnamed_file(os.fspath(directory))
    if fd < 0:
        return ""
    try:
        code = _fallocate(fd, int(nbytes))
        if code == 0:
            os.ftruncate(fd, 0)  # freed now, not when the file system gets to it
    except OSError:
        code = 0
    finally:
        os.close(fd)
    return RESERVE_REFUSALS.get(code, "")


#: file systems whose files live in memory: reserving there would take the memory
MEMORY_FILESYSTEMS = ("tmpfs", "ramfs")


def filesystem_type(directory: str | os.PathLike, mounts: str = "/proc/self/mounts") -> str:
    """The type of the file system holding ``directory`` (the mount with the longest
    mount point above it, in ``mounts``), '' if unknown."""
    try:
        where = os.path.realpath(directory)
        with open(mounts, encoding="utf-8", errors="replace") as f:
            table = [line.split() for line in f]
    except OSError:
        return ""
    best, kind = -1, ""
    for fields in table:
        if len(fields) < 3:
            continue
        point = fields[1].replace("\\040", " ")
        inside = where == point or where.startswith(point.rstrip("/") + "/")
        if inside and len(point) > best:
            best, kind = len(point), fields[2]
    return kind


def _unnamed_file(directory: str) -> int:
    """A descriptor of a file in ``directory`` that has no name (-1 if none can be made)."""
    try:
        return os.open(directory, os.O_TMPFILE | os.O_WRONLY, 0o600)
    except (OSError, AttributeError):
        pass
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=".sphlab-reserve-", dir=directory)
    except OSError:
        return -1
    try:
        os.unlink(name)
    except OSError:
        os.close(fd)
        return -1
    return fd


def _fallocate(fd: int, nbytes: int) -> int:
    """fallocate(2) of ``nbytes`` from offset 0 (mode 0): 0, or the errno it failed with.
    The system call itself, not posix_fallocate, which would write a byte per block
    where the file system cannot allocate."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)  # libc's, in the interpreter
    call = getattr(libc, "fallocate64", None) or libc.fallocate  # 64-bit offsets
    call.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    call.restype = ctypes.c_int
    return 0 if call(fd, 0, 0, nbytes) == 0 else ctypes.get_errno()


def _gb(nbytes: float) -> str:
    return f"{nbytes / 1e9:.3g} GB" if math.isfinite(nbytes) else "unlimited"

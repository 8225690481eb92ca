"""Provenance: what made a result (versions, commit, CPU, threads, date), as flat attributes.

:func:`run_provenance` returns a flat ``dict`` of str/int values, ready to be written as
netCDF global attributes (the run record) or printed in a report header:

=====================  ============================================================
``sphlab_version``     the installed package's version (package metadata)
``git_commit``         the commit of the git checkout holding sphlab's source, with
                       ``-dirty`` when tracked files differ from it; ``"none"`` when the
                       package is not a tracked file of a git checkout (an installed
                       wheel) or git cannot be run
``sphlab_source_sha256``  the SHA-256 of sphlab's own source files as they were run
                       (:func:`source_digest`): it names the code in any install, with
                       or without git, and tells a modified copy from the commit
``python_version``     e.g. ``3.11.9``
``numpy_version``, ``numba_version``, ``llvmlite_version``, ``xarray_version``,
``netCDF4_version``    versions from package metadata (``"none"`` if not installed)
``netcdf_c_version``,  the netCDF-C and HDF5 libraries netCDF4 is linked to (they
``hdf5_version``       write the compressed record)
``platform``           operating system and machine (``platform.platform()``)
``cpu_model``          the CPU's model name (``/proc/cpuinfo``, else ``platform``)
``cpu_target``         the CPU numba compiles for, LLVM's name (``znver5``): two CPUs
                       of one model name can differ in it
``cpu_count``          logical CPUs this process may use
``numba_threads``      numba threads in use (``numba.get_num_threads()`` when numba is
                       loaded; otherwise the number numba would start with)
``date_created``       the date and time, UTC, ISO 8601 (``2026-01-31T12:00:00Z``)
=====================  ============================================================

The host name is deliberately not recorded. Nothing here fails: a missing git, a
missing package or an unreadable ``/proc`` gives ``"none"``.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

#: packages whose versions are recorded (distribution name -> attribute prefix)
PACKAGES = ("numpy", "numba", "llvmlite", "xarray", "netCDF4")

_GIT_TIMEOUT = 5.0  # s; git on a slow network file system should not hang a run


def _package_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "none"


def _git(args: list[str], cwd: Path) -> str | None:
    """stdout of ``git ARGS`` run in ``cwd``, or None if git is missing or fails."""
    env = dict(os.environ, GIT_OPTIONAL_LOCKS="0", LC_ALL="C")  # never touch the index lock
    try:
        proc = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True,
                              timeout=_GIT_TIMEOUT, env=env, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def git_commit(source: str | os.PathLike | None = None) -> str | None:
    """The commit of the git checkout that tracks ``source`` (a file; default: sphlab's
    own ``__init__.py``), with ``-dirty`` appended when tracked files are modified.

    None when ``source`` is not a tracked file of a git work tree (e.g. an installed
    copy in a virtual environment that sits inside some repository), or when git is
    missing or fails.
    """
    src = Path(source) if source is not None else Path(__file__).with_name("__init__.py")
    src = src.resolve()
    cwd = src.parent
    if not cwd.is_dir():
        return None
    if _git(["ls-files", "--error-unmatch", "--", src.name], cwd) is None:
        return None  # not in a work tree, or the file is not tracked there
    head = _git(["rev-parse", "--verify", "HEAD"], cwd)
    if not head or not head.strip():
        return None
    status = _git(["status", "--porcelain", "--untracked-files=no"], cwd)
    if status is None:
        return None
    return head.strip() + ("-dirty" if status.strip() else "")


def source_digest() -> str:
    """SHA-256 (hex) of sphlab's source files (``*.py`` and ``*.json`` of the package,
    by relative path and content, in path order): the same for the same code in any
    install (a checkout, a wheel, a copy), different after any edit."""
    import hashlib

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    files = sorted(f for pattern in ("*.py", "*.json") for f in root.rglob(pattern)
                   if "__pycache__" not in f.parts)
    for f in files:
        rel = f.relative_to(root).as_posix().encode()
        try:
            data = f.read_bytes()
        except OSError:
            data = b"<unreadable>"
        h.update(len(rel).to_bytes(8, "little") + rel + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def summary(attrs: dict | None = None) -> str:
    """One line naming the code and machine of :func:`run_provenance` (``attrs``, or this
    process's): for the history of a record that later invocations continue (a resume, an
    extension), whose frames may then come from other code or another machine."""
    a = run_provenance() if attrs is None else attrs
    return (f"sphlab {a['sphlab_version']}, git {a['git_commit']}, sources sha256 "
            f"{str(a['sphlab_source_sha256'])[:16]}, numba {a['numba_version']}, "
            f"{a['cpu_model']}{target_text(a)}, {a['numba_threads']} thread"
            f"{'s' * (str(a['numba_threads']) != '1')}")


def target_text(attrs) -> str:
    """' (LLVM znver5)' when ``attrs`` name the CPU target (records before it did not)."""
    target = attrs.get("cpu_target")
    return f" (LLVM {target})" if target and target != "unknown" else ""


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, sep, value = line.partition(":")
                if sep and key.strip() in ("model name", "Model", "cpu model", "Hardware"):
                    if value.strip():
                        return " ".join(value.split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_target() -> str:
    """The CPU numba compiles for (LLVM's name: znver3, znver5, skylake-avx512, ...;
    NUMBA_CPU_NAME when set): two machines of one model name ("AMD EPYC") can differ
    here, and so can their machine code and speed. From numba's own setting when numba is
    loaded, else from llvmlite (about 30 ms); 'unknown' if neither can say."""
    try:
        if "numba" in sys.modules:
            from sphlab.calibrate import llvm_cpu_name

            return llvm_cpu_name()
        if os.environ.get("NUMBA_CPU_NAME"):
            return os.environ["NUMBA_CPU_NAME"]
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name()) or "unknown"
    except Exception:  # noqa: BLE001 - provenance must not stop a run
        return "unknown"


def cpu_count() -> int:
    """Logical CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def numba_threads() -> int:
    """numba's threads in use if numba is loaded, else the number it would start with
    (NUMBA_NUM_THREADS, else the CPU count); loading numba just to ask costs ~1 s."""
    numba = sys.modules.get("numba")
    if numba is not None:
        return int(numba.get_num_threads())
    try:
        return int(os.environ["NUMBA_NUM_THREADS"])
    except (KeyError, ValueError):
        return os.cpu_count() or 1


def _netcdf_libraries() -> tuple[str, str]:
    try:
        import netCDF4
    except ImportError:
        return "none", "none"
    return (str(getattr(netCDF4, "__netcdf4libversion__", "none")),
            str(getattr(netCDF4, "__hdf5libversion__", "none")))


def run_provenance() -> dict[str, str | int]:
    """The provenance attributes described in the module docstring, as a flat dict."""
    from sphlab import __version__

    nc_lib, hdf5_lib = _netcdf_libraries()
    attrs: dict[str, str | int] = {
        "sphlab_version": __version__,
        "git_commit": git_commit() or "none",
        "sphlab_source_sha256": source_digest(),
        "python_version": platform.python_version(),
    }
    for name in PACKAGES:
        attrs[f"{name}_version"] = _package_version(name)
    attrs.update({
        "netcdf_c_version": nc_lib,
        "hdf5_version": hdf5_lib,
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "cpu_target": cpu_target(),
        "cpu_count": cpu_count(),
        "numba_threads": numba_threads(),
        "date_created": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    })
    return attrs

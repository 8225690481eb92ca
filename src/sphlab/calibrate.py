"""CPU-dependent choices of code path, made by measurement and cached per CPU.

The neighbour search has two ways to take its candidates that give the same lists and
densities bit for bit (:func:`sphlab.neighbors._collect_neighbors`): blocks of eight
with one vector compress (``block``, :func:`sphlab.simd.search_block8`) and joined runs
with branch-free appends (``plain``). Which is faster depends on the CPU, not only on
its feature flags (a CPU with AVX-512 may still run the plain way faster, and LLVM's
generic compress may pay on a CPU without it), so the first search on a CPU times both
on a small disordered state (:func:`calibrate_search`, a fraction of a second) and
caches the winner in a small JSON file beside numba's cache (:func:`cache_path`), keyed
by CPU model, LLVM's name and features of the host CPU, and the numba and llvmlite
versions (:func:`cpu_key`). Later runs read the file.

Override with the environment variable ``SPHLAB_SEARCH``:

- ``block``: always the blocks (needs numba's LLVM >= 19);
- ``plain``: always the plain appends;
- ``auto`` (or unset): the cached measurement, measured once if missing.

The search is the only CPU-dependent choice of code path in sphlab (the other kernels
are plain numba loops that LLVM compiles for the host). ``python -m sphlab.calibrate``
prints the entry of this CPU; ``--force`` measures again.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ENV = "SPHLAB_SEARCH"
CHOICES = ("block", "plain")
FILE_NAME = "sphlab_calibration.json"

_memo: dict[str, str] = {}  # key -> path, for this process


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux; platform's answer elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_key() -> str:
    """What the choice depends on: the CPU model, the CPU numba compiles for (LLVM's host
    name and features, or NUMBA_CPU_NAME / NUMBA_CPU_FEATURES), numba and llvmlite."""
    import llvmlite
    import llvmlite.binding as llvm
    import numba
    from numba.core import config

    name = config.CPU_NAME or llvm.get_host_cpu_name()
    features = config.CPU_FEATURES
    if features is None:
        features = llvm.get_host_cpu_features().flatten()
    digest = hashlib.sha256(",".join(sorted(features.split(","))).encode()).hexdigest()[:12]
    return (f"{cpu_model()} | llvm cpu {name} features {digest} | numba {numba.__version__}"
            f" | llvmlite {llvmlite.__version__}")


def cache_path() -> Path:
    """The calibration file, beside numba's cache: in NUMBA_CACHE_DIR if set, else in
    sphlab's own __pycache__ (where numba keeps the compiled kernels), else, if that is
    not writable, in the user's cache directory."""
    from numba.core import config

    if config.CACHE_DIR:
        return Path(config.CACHE_DIR) / FILE_NAME
    here = Path(__file__).resolve().parent / "__pycache__"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here / FILE_NAME
    except OSError:
        pass
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sphlab" / FILE_NAME


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write(path: Path, key: str, entry: dict) -> None:
    """Add entry under key (other CPUs' entries kept); atomic (temp file + rename), so
    runs starting together never read a half-written file. Failure to write is not an
    error: the next run measures again."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = _read(path)
        data[key] = entry
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    except OSError:
        pass


def _blocks_compile() -> bool:
    import llvmlite.binding as llvm

    return tuple(llvm.llvm_version_info) >= (19,)


def calibrate_search(n: int = 20000, rounds: int = 7, builds: int = 3) -> dict:
    """Time both ways of the search on the same disordered state: a lattice of about n
    particles in the unit box, every particle moved by up to half a spacing (seeded), at
    the default h = 1.3 x spacing, so about half the candidate tests are hits, as in a
    moving fluid. One thread, interleaved rounds, best of each (a busy machine slows both
    alike); about 0.2 s.
    Returns {"search": "block" | "plain", "block_s": ..., "plain_s": ..., ...}."""
    import numba
    import numpy as np

    from sphlab.grid import make_grid
    from sphlab.neighbors import NeighborSearch

    side = max(8, round(n**0.5))
    s = 1.0 / side
    g = (np.arange(side) + 0.5) * s
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    rng = np.random.default_rng(15)
    x = np.clip(x + rng.uniform(-0.5, 0.5, x.size) * s, 0.0, 1.0)
    y = np.clip(y + rng.uniform(-0.5, 0.5, y.size) * s, 0.0, 1.0)
    h = 1.3 * s
    m = np.ones(x.size)
    rho = np.empty(x.size)
    searches = {}
    for path in CHOICES:
        search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, x.size, compress=path == "block")
        order = search.sort(x, y).copy()
        searches[path] = (search, x[order].copy(), y[order].copy())
        search.build(*searches[path][1:], m, rho)  # compile or load, size the buffers
    best = {path: float("inf") for path in CHOICES}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # per-thread speed: on a shared machine 2 threads wait on
    try:  # each other's slices (measured: 4x noisier), while 1 thread sees the path
        for _ in range(rounds):
            for path in CHOICES:
                search, xs, ys = searches[path]
                t0 = time.perf_counter()
                for _ in range(builds):
                    search.build(xs, ys, m, rho)
                best[path] = min(best[path], (time.perf_counter() - t0) / builds)
    finally:
        numba.set_num_threads(threads)
    choice = "block" if best["block"] < best["plain"] else "plain"
    return {"search": choice, "block_s": best["block"], "plain_s": best["plain"],
            "n": int(x.size), "threads": 1,
            "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def search_path() -> str:
    """``block`` or ``plain``: SPHLAB_SEARCH if set to one of them, else this CPU's cached
    measurement (measured and cached now if there is none)."""
    value = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if value not in (*CHOICES, "auto"):
        raise ValueError(f"{ENV}={value!r}; expected block, plain or auto")
    if value == "block":
        if not _blocks_compile():
            raise ValueError(f"{ENV}=block needs numba's LLVM >= 19 (its vector compress)")
        return value
    if value == "plain" or not _blocks_compile():
        return "plain"
    key = cpu_key()
    if key not in _memo:
        _memo[key] = _cached_or_measured(key, cache_path())
    return _memo[key]


def _cached_or_measured(key: str, path: Path, force: bool = False) -> str:
    entry = None if force else _read(path).get(key)
    if not (isinstance(entry, dict) and entry.get("search") in CHOICES):
        entry = calibrate_search()
        _write(path, key, entry)
    return entry["search"]


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sphlab.calibrate",
                                 description="Show (or measure again) this CPU's choice "
                                 "of search path.")
    ap.add_argument("--force", action="store_true", help="measure again and cache")
    args = ap.parse_args(argv)
    key, path = cpu_key(), cache_path()
    if _blocks_compile():
        _cached_or_measured(key, path, force=args.force)
    entry = _read(path).get(key, {"search": "plain", "reason": "LLVM < 19"})
    print(json.dumps({"key": key, "file": str(path), **entry,
                      "override": os.environ.get(ENV)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
